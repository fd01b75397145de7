"""`harness show RUN`: a per-cell success table with Wilson 95 % intervals."""

from __future__ import annotations

from pathlib import Path

from harness.stats import wilson_interval
from harness.store import load_runs


def cell_table(run_dirs: list[Path]):
    import pandas as pd

    df = load_runs(run_dirs)
    if df.empty:
        return pd.DataFrame(columns=["label", "task", "regime", "n", "successes", "success_rate",
                                     "ci_low", "ci_high", "mean_steps"])
    rows = []
    for (label, task, regime), g in df.groupby(["label", "task", "regime"], sort=False):
        n, k = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(k, n)
        rows.append({"label": label, "task": task, "regime": regime, "n": n, "successes": k,
                     "success_rate": k / n, "ci_low": lo, "ci_high": hi,
                     "mean_steps": float(g["steps"].mean())})
    return pd.DataFrame(rows).sort_values(["task", "regime", "label"], kind="stable").reset_index(drop=True)


def format_table(table) -> str:
    if table.empty:
        return "(no episodes logged yet)"
    head = ["method", "task", "regime", "n", "success", "95% CI (Wilson)", "mean steps"]
    body = [[r.label, r.task, r.regime, str(r.n), f"{100 * r.success_rate:5.1f}%  ({r.successes}/{r.n})",
             f"[{100 * r.ci_low:5.1f}, {100 * r.ci_high:5.1f}]", f"{r.mean_steps:.0f}"]
            for r in table.itertuples()]
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    fmt = lambda row: "  ".join(x.ljust(w) for x, w in zip(row, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt(head), fmt(["-" * w for w in widths]), *map(fmt, body)])
