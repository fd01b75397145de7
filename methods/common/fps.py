"""Farthest point sampling: a fixed number of well-spread points from each frame's cloud."""

from __future__ import annotations

import numpy as np


def farthest_point_sample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """(P, 3) -> (n, 3). Exact FPS from a seeded start point; with fewer than n points, the cloud is
    repeated (sampled with replacement) so every frame yields the same count; an empty cloud -> zeros."""
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(1)]
    rng = np.random.default_rng(seed)
    if len(pts) == 0:
        return np.zeros((n, 3), np.float32)
    if len(pts) <= n:
        return pts[rng.choice(len(pts), n, replace=len(pts) < n)] if len(pts) < n else pts.copy()
    try:  # fpsample (C++) when installed: same result as the loop below, about 6x faster
        import fpsample

        idx = fpsample.fps_sampling(pts, n, start_idx=int(rng.integers(len(pts))))
        return pts[np.asarray(idx, int)]
    except ImportError:
        pass
    chosen = np.empty(n, int)
    chosen[0] = rng.integers(len(pts))
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for i in range(1, n):
        chosen[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[i]], axis=1))
    return pts[chosen]
