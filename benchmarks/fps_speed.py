"""Farthest point sampling on rendered frames: methods/common/fps.py's loop (`fps_indices`) against
its reference (`fps_indices_reference`, what decoders up to method version 14 were trained on), in
one process on the same clouds; the ratio is what to compare. Every cloud's picks are compared as
well: they must be equal, or decoders trained on them differ.

    .venv/bin/python benchmarks/fps_speed.py [--task maniskill/PickCube] [--frames 20] [--size 64] [--points 128]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def clouds(task_name: str, frames: int, size: int) -> dict[str, list[np.ndarray]]:
    """Robot pixels and all valid pixels of the first frame of `frames` seeds."""
    from harness.catalog import TASKS
    from tasks.base import TaskOptions

    task = TASKS.get(task_name)(TaskOptions(render=True, image_size=(size, size)))
    out: dict[str, list[np.ndarray]] = {"robot": [], "scene": []}
    try:
        for seed in range(frames):
            obs = task.reset(seed)
            xyz = obs.xyz.reshape(-1, 3).astype(np.float32)
            ok = np.isfinite(xyz).all(1)
            out["scene"].append(xyz[ok])
            out["robot"].append(obs.xyz[obs.robot_mask].astype(np.float32))
    finally:
        task.close()
    return out


def time_picks(fn, cloud_list: list[np.ndarray], n: int) -> tuple[float, list[np.ndarray]]:
    picks = []
    start = time.perf_counter()
    for c in cloud_list:
        picks.append(fn(c, n, 0))
    return time.perf_counter() - start, picks


def main() -> None:
    sys.path.insert(0, str(ROOT))
    from methods.common.fps import fps_indices, fps_indices_reference

    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="maniskill/PickCube")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--points", type=int, default=128)
    a = ap.parse_args()
    for kind, cl in clouds(a.task, a.frames, a.size).items():
        cl = [c for c in cl if len(c) > a.points]
        t_ref, p_ref = time_picks(fps_indices_reference, cl, a.points)
        t_fast, p_fast = time_picks(fps_indices, cl, a.points)
        same = sum(np.array_equal(x, y) for x, y in zip(p_ref, p_fast, strict=True))
        row = {"task": a.task, "cloud": kind, "clouds": len(cl), "mean_points": int(np.mean([len(c) for c in cl])),
               "points": a.points, "reference_ms": round(1e3 * t_ref / len(cl), 2),
               "fast_ms": round(1e3 * t_fast / len(cl), 2), "ratio": round(t_ref / t_fast, 1),
               "same_picks": same}
        print(json.dumps(row))


if __name__ == "__main__":
    main()
