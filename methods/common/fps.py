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


# -- many clouds at once ----------------------------------------------------------------------------------
# fps_indices' picks, bit for bit, for a batch of clouds (a clip's 49 frames), in compiled code (numba, which
# robosuite brings) on every core. Each cloud is binned into a grid of cells (leaves of at most _LEAF points),
# so that a pick updates only the points it can have come nearer to: a leaf whose box is farther from the new
# pick than its farthest point's distance keeps every distance, and a cell farther than the largest distance
# of all is not looked at. The distances that are computed are fps_indices' ((dx² + dy²) + dz², then the
# square root, in float32; no fused multiply-add), the skipped ones would not have changed (the bounds keep
# a margin of 1e-5, ~100x float32's error), and ties go to the lowest index, so every pick is the same.
_GRID = 8  # cells a side
_LEAF = 64  # points a leaf at most
_kernel = None


def fps_indices_batch(clouds, n: int, starts, workers: int | None = None) -> np.ndarray:
    """(F, n) int: row f is fps_indices(clouds[f], n, starts[f]), bit for bit. `clouds`: an (F, P, 3) array or
    F arrays of (P_f, 3), finite; `workers`: threads (default: the usable cores). 49 frames of 16,384
    points to 512: ~14x the per-frame loop on 2 cores (benchmarks/bench_fps.py). Without numba, that loop."""
    clouds = [np.asarray(c, np.float32).reshape(-1, 3) for c in clouds]
    starts = [int(s) for s in starts]
    if len(starts) != len(clouds):
        raise ValueError(f"fps_indices_batch: {len(clouds)} clouds but {len(starts)} start points")
    if n < 1 or any(not 0 <= s < len(c) for c, s in zip(clouds, starts)):
        raise ValueError("fps_indices_batch: n must be >= 1 and each start an index of its cloud")
    out = np.empty((len(clouds), n), np.int64)
    kernel = _compiled()
    # The grid's bounds need finite coordinates whose float32 squared distances cannot overflow (a NaN's
    # max is NaN, so this is also the check for finite values).
    plain = [c.size == 0 or np.abs(c).max() < 1e15 for c in clouds]
    if kernel is None or not all(plain):
        for f, (c, s) in enumerate(zip(clouds, starts)):
            out[f] = fps_indices(c, n, s)
        return out
    cols = [np.ascontiguousarray(c.T) for c in clouds]
    run = lambda f: kernel(cols[f][0], cols[f][1], cols[f][2], n, starts[f], _GRID, _LEAF, out[f])  # noqa: E731
    if workers is None:
        import os

        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    workers = min(len(clouds), workers)
    if workers <= 1:
        for f in range(len(clouds)):
            run(f)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers) as pool:  # the kernel releases the GIL
            list(pool.map(run, range(len(clouds))))
    return out


def farthest_point_sample_batch(clouds, n: int, seeds, workers: int | None = None) -> np.ndarray:
    """(F, n, 3): row f is farthest_point_sample(clouds[f], n, seeds[f]), bit for bit (the same start
    points, the same picks; fps_indices_batch for the clouds with more than n points)."""
    pts = []
    for c in clouds:
        p = np.asarray(c, np.float32).reshape(-1, 3)
        pts.append(p if np.isfinite(p).all() else p[np.isfinite(p).all(1)])  # farthest_point_sample's rows
    seeds = list(seeds)
    if len(seeds) != len(pts):
        raise ValueError(f"farthest_point_sample_batch: {len(pts)} clouds but {len(seeds)} seeds")
    out = np.empty((len(pts), n, 3), np.float32)
    big, starts = [], []
    for f, (p, seed) in enumerate(zip(pts, seeds)):
        if len(p) <= n:
            out[f] = farthest_point_sample(p, n, seed)
        else:
            big.append(f)
            starts.append(int(np.random.default_rng(seed).integers(len(p))))
    if big:
        picks = fps_indices_batch([pts[f] for f in big], n, starts, workers)
        for f, idx in zip(big, picks):
            out[f] = pts[f][idx]
    return out


def _compiled():
    """The numba kernel (compiled on first use, cached beside this file), or None without numba."""
    global _kernel
    if _kernel is None:
        try:
            import numba
        except ImportError:
            _kernel = False
        else:
            _kernel = numba.njit(nogil=True, cache=True)(_fps_grid)
    return _kernel or None


def _fps_grid(X, Y, Z, n, start, g, leaf, out):  # pragma: no cover - runs compiled
    """fps_indices(cloud, n, start) into `out` for one cloud given as its axes X, Y, Z (float32)."""
    P = X.shape[0]
    lo0, lo1, lo2 = float(X.min()), float(Y.min()), float(Z.min())
    s0 = max(float(X.max()) - lo0, 1e-300)
    s1 = max(float(Y.max()) - lo1, 1e-300)
    s2 = max(float(Z.max()) - lo2, 1e-300)
    C = g * g * g
    # Points by cell (a counting sort: within a cell, by index), each cell's points in leaves of <= leaf.
    cell = np.empty(P, np.int64)
    top = float(g - 1)
    for i in range(P):  # cell coordinates: min(floor((v - lo) / span * g), g - 1), clamped before int()
        a = int(min((float(X[i]) - lo0) / s0 * g, top))
        b = int(min((float(Y[i]) - lo1) / s1 * g, top))
        c = int(min((float(Z[i]) - lo2) / s2 * g, top))
        cell[i] = (a * g + b) * g + c
    counts = np.zeros(C + 1, np.int64)
    for i in range(P):
        counts[cell[i] + 1] += 1
    for c in range(C):
        counts[c + 1] += counts[c]
    order = np.empty(P, np.int64)
    fill = counts[:-1].copy()
    for i in range(P):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    cl = np.empty(C + 1, np.int64)  # cell c's leaves: cl[c] .. cl[c + 1] - 1
    B = 0
    for c in range(C):
        cl[c] = B
        B += (counts[c + 1] - counts[c] + leaf - 1) // leaf
    cl[C] = B
    ls = np.empty(B + 1, np.int64)  # leaf j's points (in cell order): ls[j] .. ls[j + 1] - 1
    j = 0
    for c in range(C):
        s, e = counts[c], counts[c + 1]
        while s < e:
            ls[j] = s
            j += 1
            s += leaf
    ls[B] = P
    x, y, z = X[order], Y[order], Z[order]
    lo_x, lo_y, lo_z = np.empty(B), np.empty(B), np.empty(B)
    hi_x, hi_y, hi_z = np.empty(B), np.empty(B), np.empty(B)
    for j in range(B):
        s, e = ls[j], ls[j + 1]
        lo_x[j], lo_y[j], lo_z[j] = x[s:e].min(), y[s:e].min(), z[s:e].min()
        hi_x[j], hi_y[j], hi_z[j] = x[s:e].max(), y[s:e].max(), z[s:e].max()
    # A tournament tree over the leaves: (largest distance, lowest index at it) of each subtree.
    T = 1
    while T < B:
        T *= 2
    best = np.full(2 * T, np.float32(-1.0))
    arg = np.full(2 * T, P)
    reach2 = np.empty(B)  # a leaf's largest distance, squared, with the margin
    dist = np.empty(P, np.float32)
    c = start
    out[0] = c
    cx, cy, cz = X[c], Y[c], Z[c]
    for j in range(B):
        m, mi = np.float32(-1.0), 0
        for i in range(ls[j], ls[j + 1]):
            dx, dy, dz = x[i] - cx, y[i] - cy, z[i] - cz
            d = np.sqrt((dx * dx + dy * dy) + dz * dz)
            dist[i] = d
            if d > m:
                m, mi = d, i
        best[T + j], arg[T + j] = m, order[mi]
        reach2[j] = float(m) * float(m) * (1 + 4e-5)
    for t in range(T - 1, 0, -1):
        l, r = 2 * t, 2 * t + 1
        if best[r] > best[l] or (best[r] == best[l] and arg[r] < arg[l]):
            best[t], arg[t] = best[r], arg[r]
        else:
            best[t], arg[t] = best[l], arg[l]
    for k in range(1, n):
        far = best[1]
        c = arg[1]  # the farthest point, the lowest index among equals: np.argmax's pick
        out[k] = c
        if far <= 0:  # every distance is 0 already: nothing comes nearer
            continue
        cx, cy, cz = X[c], Y[c], Z[c]
        fx, fy, fz = float(cx), float(cy), float(cz)
        r = float(far) * (1 + 1e-5)  # no distance is above `far`: a cell beyond it has nothing to update
        # The cells of the box [c - r, c + r] (the binning's formula, monotone, clamped into the grid).
        a0, a1 = int(min(max((fx - r - lo0) / s0 * g, 0.0), top)), int(min(max((fx + r - lo0) / s0 * g, 0.0), top))
        b0, b1 = int(min(max((fy - r - lo1) / s1 * g, 0.0), top)), int(min(max((fy + r - lo1) / s1 * g, 0.0), top))
        c0, c1 = int(min(max((fz - r - lo2) / s2 * g, 0.0), top)), int(min(max((fz + r - lo2) / s2 * g, 0.0), top))
        for a in range(a0, a1 + 1):
            for b in range(b0, b1 + 1):
                row = (a * g + b) * g
                for j in range(cl[row + c0], cl[row + c1 + 1]):
                    if best[T + j] <= 0:
                        continue
                    gx = max(lo_x[j] - fx, fx - hi_x[j], 0.0)
                    gy = max(lo_y[j] - fy, fy - hi_y[j], 0.0)
                    gz = max(lo_z[j] - fz, fz - hi_z[j], 0.0)
                    if gx * gx + gy * gy + gz * gz > reach2[j]:
                        continue  # the leaf's box is farther than its farthest point: no distance changes
                    m, mi = np.float32(-1.0), 0
                    for i in range(ls[j], ls[j + 1]):
                        dx, dy, dz = x[i] - cx, y[i] - cy, z[i] - cz
                        v = min(dist[i], np.sqrt((dx * dx + dy * dy) + dz * dz))
                        dist[i] = v
                        if v > m:
                            m, mi = v, i
                    t = T + j
                    best[t], arg[t] = m, order[mi]
                    reach2[j] = float(m) * float(m) * (1 + 4e-5)
                    t //= 2
                    while t >= 1:
                        l, rr = 2 * t, 2 * t + 1
                        if best[rr] > best[l] or (best[rr] == best[l] and arg[rr] < arg[l]):
                            nb, na = best[rr], arg[rr]
                        else:
                            nb, na = best[l], arg[l]
                        if nb == best[t] and na == arg[t]:
                            break
                        best[t], arg[t] = nb, na
                        t //= 2
