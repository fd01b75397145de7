"""Farthest point sampling: a fixed number of well-spread points from each frame's cloud."""

from __future__ import annotations

import numpy as np

try:  # C++ exact FPS, ~7x faster than the loop below (a dependency; the loop stays as the reference)
    import fpsample as _fpsample
except ImportError:  # pragma: no cover - a platform without its wheel
    _fpsample = None


def backend() -> str:
    return "fpsample" if _fpsample is not None else "numpy"


def fps_indices_loop(pts: np.ndarray, n: int, start: int) -> np.ndarray:
    """The reference: exact FPS from `start`; among equally far points the lowest index wins."""
    chosen = np.empty(n, int)
    chosen[0] = start
    dist = np.linalg.norm(pts - pts[start], axis=1)
    for i in range(1, n):
        chosen[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[i]], axis=1))
    return chosen


def fps_indices(pts: np.ndarray, n: int, start: int) -> np.ndarray:
    """The loop's indices, by fpsample when installed. fpsample breaks ties (pixels at the far
    plane are equally far) towards the last index, so it runs on the reversed cloud and its indices
    are mapped back: the lowest index wins, as in the loop, and decoders trained either way match."""
    if _fpsample is None:
        return fps_indices_loop(pts, n, start)
    last = len(pts) - 1
    idx = _fpsample.fps_sampling(np.ascontiguousarray(pts[::-1]), n, start_idx=last - start)
    return last - np.asarray(idx, int)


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
    return pts[fps_indices(pts, n, int(rng.integers(len(pts))))]
