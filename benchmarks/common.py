"""What the compute benchmarks share: a best-of-k timer, the result record every `run()` returns, and
the `__main__` that prints it as JSON.

Every benchmark module has `run(quick: bool = False) -> list[dict]`, one dict per figure:
{"benchmark", "measured", "unit", "goal", "met", "detail"} (`result` below builds one).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def best_of(fn: Callable[[], Any], k: int = 3, warmup: int = 1) -> tuple[float, list[float]]:
    """(best, all) wall seconds of `k` calls of `fn` after `warmup` untimed ones. The best is what to
    compare: on a shared machine every other call is slower for reasons that are not the code's."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(k):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times), times


def result(benchmark: str, measured: float, unit: str, goal: str, met: bool, **detail: Any) -> dict:
    """One figure of a benchmark, in the shape run_all.py reads."""
    return {"benchmark": benchmark, "measured": float(measured), "unit": unit, "goal": goal, "met": bool(met),
            "detail": _plain(detail)}


def _plain(x: Any) -> Any:
    """numpy scalars and arrays, tuples and paths as JSON values; non-finite floats as None."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "tolist"):
        return _plain(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Path):
        return str(x)
    return x


def print_json(results: list[dict]) -> None:
    print(json.dumps(results, indent=2))


def main(run: Callable[..., list[dict]], description: str | None = None) -> None:
    """The `__main__` of a benchmark module: `--quick` for the smaller, faster variant."""
    ap = argparse.ArgumentParser(description=(description or "").strip().splitlines()[0] if description else None)
    ap.add_argument("--quick", action="store_true", help="a smaller, faster variant (same checks, less work)")
    a = ap.parse_args()
    print_json(run(quick=a.quick))
