"""Steps per second of each simulator adapter, with and without rendering, in one process.

    .venv/bin/python benchmarks/sim_speed.py [--steps 200] [--size 128]

Reports absolute rates (machine-dependent) and the render/no-render ratio per simulator, which is
what to compare across changes, and the rate of a rendered task observed only every
`--observe-every` steps (`Task.step(observe=False)` between; 98 = one open-loop chunk of 49 rows x 2
control steps, as the runner does). Random actions within the task's action box; resets every horizon.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from harness.catalog import TASKS  # noqa: E402
from tasks.base import TaskOptions  # noqa: E402


def measure(name: str, render: bool, steps: int, size: int, observe_every: int = 1) -> dict:
    cls = TASKS.get(name)
    t = time.perf_counter()
    task = cls(TaskOptions(render=render, image_size=(size, size)))
    build = time.perf_counter() - t
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    task.reset(0)
    reset = time.perf_counter() - t
    t = time.perf_counter()
    for i in range(steps):
        if i and i % task.spec.horizon == 0:
            task.reset(i)
        task.step(rng.uniform(task.spec.action_low, task.spec.action_high), observe=(i + 1) % observe_every == 0)
    rate = steps / (time.perf_counter() - t)
    task.close()
    return {"task": name, "render": render, "observe_every": observe_every, "build_s": round(build, 2),
            "reset_s": round(reset, 3), "steps_per_s": round(rate, 1)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--tasks", nargs="*", default=["maniskill/PickCube", "robosuite/Lift"])
    ap.add_argument("--observe-every", type=int, default=98)
    args = ap.parse_args()
    modes = ((False, 1), (True, 1), (True, args.observe_every))
    rows = [measure(n, r, args.steps, args.size, k) for n in args.tasks for r, k in modes]
    for row in rows:
        print(json.dumps(row))
    for n in args.tasks:
        a, b, c = [r["steps_per_s"] for r in rows if r["task"] == n]
        print(f"{n}: {a:.0f} steps/s state-only, {b:.0f} steps/s with one {args.size}x{args.size} "
              f"RGB-D+segmentation camera (render costs {a / b:.1f}x), {c:.0f} steps/s observing every "
              f"{args.observe_every}th step ({c / b:.1f}x the rendered rate)")


if __name__ == "__main__":
    main()
