"""Chamfer-L1 of two clouds of 100,000 points each: goal under 5 s.

`harness.metrics4d.chamfer_l1` (a KD-tree each way: scipy's cKDTree) on a truth cloud (points on a table
top, a cube and a sphere, 1 mm noise) and a prediction (the same surfaces, shifted 5 mm and with 5 mm of
noise, drawn independently: no point of one is a point of the other). Best of k calls. detail also has the
value against a brute-force Chamfer-L1 (every pair's distance, in blocks) on the first 3,000 points of
each: equal to float64 rounding.

    .venv/bin/python benchmarks/bench_chamfer.py [--quick]     # --quick: fewer repeats
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import best_of, main, result  # noqa: E402

N = 100_000
GOAL_S = 5.0


def scene_cloud(n: int, seed: int, shift: float = 0.0, noise: float = 0.001):
    """(n, 3) float64: a quarter of the points on a sphere (r 5 cm), a quarter on a cube's faces (8 cm),
    the rest on a 0.8 m table top; `shift` added to x, Gaussian `noise` to every coordinate."""
    import numpy as np

    rng = np.random.default_rng(seed)
    k = n // 4
    d = rng.normal(size=(k, 3))
    sphere = 0.05 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.1, 0.1, 0.05]
    face = rng.integers(0, 6, k)
    cube = rng.uniform(-0.04, 0.04, (k, 3))
    cube[np.arange(k), face % 3] = np.where(face < 3, -0.04, 0.04)
    cube += [-0.1, 0.0, 0.04]
    table = np.column_stack([rng.uniform(-0.4, 0.4, (n - 2 * k, 2)), np.zeros(n - 2 * k)])
    pts = np.concatenate([sphere, cube, table])
    pts[:, 0] += shift
    return pts + rng.normal(0, noise, pts.shape)


def brute_chamfer_l1(p, t, block: int = 500) -> float:
    """(mean_p min_t |p - t| + mean_t min_p |t - p|) / 2 from every pair's distance, in blocks."""
    import numpy as np

    def one_way(a, b):
        return np.concatenate([np.sqrt(((a[i:i + block, None, :] - b[None]) ** 2).sum(-1)).min(1)
                               for i in range(0, len(a), block)]).mean()

    return float((one_way(p, t) + one_way(t, p)) / 2.0)


def run(quick: bool = False) -> list[dict]:
    from harness.metrics4d import chamfer_l1

    truth = scene_cloud(N, 0)
    pred = scene_cloud(N, 1, shift=0.005, noise=0.005)
    best, times = best_of(lambda: chamfer_l1(pred, truth), k=2 if quick else 3)
    value = chamfer_l1(pred, truth)
    small_kd = chamfer_l1(pred[:3000], truth[:3000])
    small_brute = brute_chamfer_l1(pred[:3000], truth[:3000])
    return [result(f"chamfer_l1_{N // 1000}k_x_{N // 1000}k", best, "s", f"< {GOAL_S:g} s", best < GOAL_S,
                   points=[N, N], value=value, times_s=[round(t, 4) for t in times],
                   check_3000_kdtree=small_kd, check_3000_brute=small_brute,
                   check_abs_diff=abs(small_kd - small_brute), implementation="scipy.spatial.cKDTree, each way",
                   load_average_1min=round(os.getloadavg()[0], 2))]


if __name__ == "__main__":
    main(run, __doc__)
