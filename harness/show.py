"""`harness show RUN`: a per-cell success table with Wilson 95 % intervals."""

from __future__ import annotations

from pathlib import Path


def cell_table(run_dirs: list[Path]):
    """One row per (label, task, regime) of the runs' success cells (harness.results), sorted."""
    from harness.results import cells_from_runs

    cells = cells_from_runs(run_dirs)
    cells = cells[cells["metric"] == "success_rate"].rename(columns={"value": "success_rate"})
    cols = ["run_id", "method", "label", "task", "regime", "n", "successes", "success_rate", "ci_low", "ci_high",
            "mean_steps"]
    if cells.empty:
        return cells.reindex(columns=cols)
    return cells[cols].sort_values(["task", "regime", "label", "run_id"], kind="stable").reset_index(drop=True)


def format_table(table) -> str:
    if table.empty:
        return "(no episodes logged yet)"
    from harness.tables.base import marked_label

    head = ["method", "task", "regime", "n", "success", "95% CI (Wilson)", "mean steps"]
    # Counts are whole numbers, though a frame that also holds metric cells stores them as floats.
    # A stand-in's row says so, whatever the suite called it.
    body = [[marked_label(r.method, r.label), r.task, r.regime, str(int(r.n)), f"{100 * r.success_rate:5.1f}%  ({int(r.successes)}/{int(r.n)})",
             f"[{100 * r.ci_low:5.1f}, {100 * r.ci_high:5.1f}]", f"{r.mean_steps:.0f}"]
            for r in table.itertuples()]
    if table["run_id"].nunique() > 1:  # several runs: say which row is whose
        head = ["run"] + head
        body = [[r.run_id] + row for r, row in zip(table.itertuples(), body)]
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    fmt = lambda row: "  ".join(x.ljust(w) for x, w in zip(row, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt(head), fmt(["-" * w for w in widths]), *map(fmt, body)])


# The 4D metrics `show` lists for world-model runs (the gen4d suite), with their digits.
WORLD_METRICS = {"psnr": 2, "ssim": 3, "absrel": 3, "delta1": 3, "chamfer_l1": 4}


def world_table(run_dirs: list[Path]):
    """One row per (label, task, regime) of world-model runs: the mean of each 4D metric (NaN: not produced)."""
    from harness.results import cells_from_runs

    cells = cells_from_runs(run_dirs)
    cells = cells[cells["suite"].isin(["gen4d"]) & cells["metric"].isin(list(WORLD_METRICS))] if len(cells) else cells
    if cells.empty:
        return cells
    wide = cells.pivot_table(index=["run_id", "method", "label", "task", "regime"], columns="metric", values="value",
                             aggfunc="first").reset_index()
    n = cells.groupby(["run_id", "method", "label", "task", "regime"])["n"].max().reset_index()
    wide = wide.merge(n, on=["run_id", "method", "label", "task", "regime"])
    return wide.reindex(columns=["run_id", "method", "label", "task", "regime", "n", *WORLD_METRICS]).sort_values(
        ["task", "regime", "label"], kind="stable").reset_index(drop=True)


def format_world_table(table) -> str:
    from harness.tables.base import marked_label

    head = ["method", "task", "regime", "n", *WORLD_METRICS]
    body = [[marked_label(r["method"], r["label"]), r["task"], r["regime"], str(int(r["n"]))]
            + ["-" if r[m] != r[m] else f"{r[m]:.{d}f}" for m, d in WORLD_METRICS.items()]
            for _, r in table.iterrows()]
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    fmt = lambda row: "  ".join(x.ljust(w) for x, w in zip(row, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt(head), fmt(["-" * w for w in widths]), *map(fmt, body)])


def format_runs(run_dirs: list[Path]) -> str:
    """What `harness run` and `harness show` print: the success table, and the 4D metrics of world-model runs."""
    world = world_table(run_dirs)
    success = cell_table(run_dirs)
    if world.empty or not success.empty:
        out = [format_table(success)]
    else:
        out = []
    if not world.empty:
        out.append("4D generation (means over episodes; - : not produced):\n" + format_world_table(world))
    return "\n\n".join(out)
