"""Farthest point sampling: a fixed number of well-spread points from each frame's cloud."""

from __future__ import annotations

import numpy as np


def fps_indices_reference(pts: np.ndarray, n: int, start: int) -> np.ndarray:
    """The definition (every decoder up to method version 14 was trained on its picks): exact FPS from
    `start` on float32 Euclidean distances; among equally far points the lowest index wins."""
    chosen = np.empty(n, int)
    chosen[0] = start
    dist = np.linalg.norm(pts - pts[start], axis=1)
    for i in range(1, n):
        chosen[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[i]], axis=1))
    return chosen


def fps_indices(pts: np.ndarray, n: int, start: int) -> np.ndarray:
    """The reference's picks, bit for bit, 2-5x faster (a robot's ~400 pixels / a frame's 4096;
    benchmarks/fps_speed.py): the axes as rows and in-place arithmetic in the order `np.linalg.norm`
    sums (x² + y², then + z², then the square root), so every distance, and so every tie, is the
    same. fpsample is not used: it compares squared distances, which the float32 square root can
    round equal, and picks otherwise on such ties (31 of PickCube's 3920 demo frames)."""
    cols = np.ascontiguousarray(pts.T, dtype=np.float32)  # (3, P): one row per axis
    diff, dist_c = np.empty_like(cols), np.empty_like(cols[0])
    chosen = np.empty(n, int)
    chosen[0] = start
    dist = _distances(cols, start, diff, dist_c).copy()
    for i in range(1, n):
        chosen[i] = int(np.argmax(dist))
        np.minimum(dist, _distances(cols, chosen[i], diff, dist_c), out=dist)
    return chosen


def _distances(cols: np.ndarray, c: int, diff: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Distances from point c into `out`, as np.linalg.norm rounds them: ((dx² + dy²) + dz²) ** 0.5."""
    np.subtract(cols, cols[:, c : c + 1], out=diff)
    np.multiply(diff, diff, out=diff)
    np.add(diff[0], diff[1], out=out)
    np.add(out, diff[2], out=out)
    return np.sqrt(out, out=out)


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
