"""Farthest point sampling of a clip: 49 frames of 16,384 points each, 512 points a frame: goal under
100 ms in all.

The frames are pointmap-like clouds made here (no simulator): a 128 x 128 grid of points (a 128 px
pointmap's pixel count) over a table top with a cube that moves from frame to frame and a sloped arm,
with 1 mm of noise. Before: methods/common/fps.py's `farthest_point_sample` once per frame, as
decoder.frame_inputs calls it. After: `farthest_point_sample_batch` over the 49 frames at once (numba,
every core; its first call in a process compiles or loads the kernel: `first_call_s`, not in the figure).
The picks of the two are compared frame by frame: they must be equal (decoders are trained on them). Best
of k calls each. detail also has the CPU seconds of a call (all threads), the time on one thread (what a
loaded machine gives), and the time on a harder cloud (16,384 points uniform in a cube).

    .venv/bin/python benchmarks/bench_fps.py [--quick]     # --quick: fewer repeats
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import best_of, main, result  # noqa: E402

FRAMES, SIDE, POINTS = 49, 128, 512
GOAL_MS = 100.0


def pointmap_clip(seed: int = 0, frames: int = FRAMES, side: int = SIDE):
    """(frames, side * side, 3) float32: a table top (0.8 m square) with a 8 cm cube circling on it and an
    arm sloping down into the view, 1 mm noise, as a top-down pointmap would see them."""
    import numpy as np

    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(-0.4, 0.4, side), np.linspace(-0.4, 0.4, side), indexing="ij")
    out = []
    for f in range(frames):
        z = np.zeros_like(u)
        cx, cy = 0.1 * np.cos(f / 8), 0.1 * np.sin(f / 8)
        z[(abs(u - cx) < 0.04) & (abs(v - cy) < 0.04)] = 0.04
        arm = (abs(v - 0.2 + 0.005 * f) < 0.03) & (u > -0.1)
        z[arm] = 0.3 - 0.5 * (u[arm] + 0.1)
        out.append(np.stack([u, v, z], -1).reshape(-1, 3) + rng.normal(0, 0.001, (side * side, 3)))
    return np.asarray(out, np.float32)


def run(quick: bool = False) -> list[dict]:
    import numpy as np

    from methods.common.fps import farthest_point_sample, farthest_point_sample_batch

    k = 2 if quick else 5
    clip = pointmap_clip()
    seeds = list(range(FRAMES))
    start = time.perf_counter()
    farthest_point_sample_batch(clip[:1], POINTS, seeds[:1])
    first_call_s = time.perf_counter() - start

    def before():
        return np.stack([farthest_point_sample(frame, POINTS, s) for frame, s in zip(clip, seeds)])

    def after():
        return farthest_point_sample_batch(clip, POINTS, seeds)

    same = np.array_equal(before(), after())
    before_s, _ = best_of(before, k=1 if quick else 2, warmup=0)
    after_s, after_all = best_of(after, k=k)
    one_thread_s, _ = best_of(lambda: farthest_point_sample_batch(clip, POINTS, seeds, workers=1), k=k)
    cpu = time.process_time()
    after()
    after_cpu_s = time.process_time() - cpu

    cube = np.random.default_rng(1).uniform(-0.4, 0.4, (FRAMES, SIDE * SIDE, 3)).astype(np.float32)
    cube_same = np.array_equal(np.stack([farthest_point_sample(c, POINTS, s) for c, s in zip(cube, seeds)]),
                               farthest_point_sample_batch(cube, POINTS, seeds))
    cube_s, _ = best_of(lambda: farthest_point_sample_batch(cube, POINTS, seeds), k=k)
    ms = 1e3 * after_s
    return [result(f"fps_{FRAMES}x{SIDE * SIDE}_to_{POINTS}", ms, "ms", f"< {GOAL_MS:g} ms", ms < GOAL_MS and same,
                   after_ms=round(ms, 2), before_ms=round(1e3 * before_s, 1), speedup=round(before_s / after_s, 1),
                   same_picks=same, after_all_ms=[round(1e3 * t, 2) for t in after_all],
                   after_cpu_ms=round(1e3 * after_cpu_s, 2), one_thread_ms=round(1e3 * one_thread_s, 2),
                   first_call_s=round(first_call_s, 2), uniform_cube_ms=round(1e3 * cube_s, 2),
                   uniform_cube_same_picks=cube_same, cores=len(os.sched_getaffinity(0)),
                   load_average_1min=round(os.getloadavg()[0], 2))]


if __name__ == "__main__":
    main(run, __doc__)
