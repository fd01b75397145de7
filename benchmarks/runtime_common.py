"""What the runtime benchmarks (bench_overhead, bench_scaling, bench_memory) share: the repository on
sys.path, the rendering back-end, the result record every `run()` returns, units from a suite's plan,
and the `__main__` that prints the records as JSON.

Every benchmark module has `run(quick: bool = False) -> list[dict]`, one dict per figure:
{"benchmark", "measured", "unit", "goal", "met", "detail"}.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")  # docs: PLATFORM.md; set before mujoco is imported

from benchmarks.common import main, result  # noqa: E402,F401  (the record and __main__ every benchmark shares)


def plan_units(suite: str, profile: str, cache_dir: Path | None = None, out: Path | None = None,
               where: Callable | None = None) -> list:
    """The evaluation units of `suite` at `profile` (harness.runner.plan), those `where(unit)` keeps, in the
    order `harness run` runs them (by task, regime, method, label, seed). Without `cache_dir` / `out`, a
    temporary folder stands for them (planning writes nothing; trained units would point into it)."""
    from harness.runner import RunOptions, plan

    with tempfile.TemporaryDirectory(prefix="bench-plan-") as tmp:
        p = plan(RunOptions(suite=suite, profile=profile, cache_dir=cache_dir or Path(tmp) / "cache",
                            out=out or Path(tmp) / "run", skip_unavailable=True, quiet=True))
    units = [u for u in p.units if where is None or where(u)]
    units.sort(key=lambda u: (u.task, u.regime, u.method, u.label, u.seed))
    return units


def untrained(unit) -> bool:
    """A unit whose method needs no training (nothing is fitted to evaluate it)."""
    return unit.train_seeds is None and unit.checkpoint is None
