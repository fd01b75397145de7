"""Mean reset time of a ManiSkill task (its scene rebuilt on every reset), with the process's loaded
objects frozen out of the garbage collector before the first env (tasks.sim_env.freeze_loaded_objects,
what the adapter does) and without, each in a fresh process; the ratio is what to compare.

    .venv/bin/python benchmarks/reset_speed.py [--task maniskill/PickCube] [--resets 30] [--size 64]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def measure(task: str, resets: int, size: int, freeze: bool) -> dict:
    import time

    sys.path.insert(0, str(ROOT))
    import tasks.sim_env as sim_env
    from harness.catalog import TASKS
    from tasks.base import TaskOptions

    if not freeze:
        sim_env._FROZEN = True  # as if done already: the adapter's call then does nothing
    t = TASKS.get(task)(TaskOptions(render=True, image_size=(size, size)))
    t.reset(0)
    start = time.perf_counter()
    for seed in range(1, resets + 1):
        t.reset(seed)
    mean = (time.perf_counter() - start) / resets
    t.close()
    return {"task": task, "freeze": freeze, "resets": resets, "reset_s": round(mean, 4)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="maniskill/PickCube")
    ap.add_argument("--resets", type=int, default=30)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--child", choices=["freeze", "no-freeze"], help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(measure(a.task, a.resets, a.size, a.child == "freeze")))
        return
    rows = []
    for mode in ("no-freeze", "freeze"):
        out = subprocess.run([sys.executable, __file__, "--task", a.task, "--resets", str(a.resets),
                              "--size", str(a.size), "--child", mode], capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]))
    print(f"{a.task}: reset {rows[0]['reset_s']:.3f} s without the freeze, {rows[1]['reset_s']:.3f} s with it "
          f"({rows[0]['reset_s'] / rows[1]['reset_s']:.1f}x)")


if __name__ == "__main__":
    main()
