"""Queries over cells shared by the table modules."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from harness.results import ResultSet


@dataclass(frozen=True)
class Column:
    method: str
    variant: str | None
    label: str | None


def _isnull(x) -> bool:
    return x is None or (isinstance(x, float) and x != x)


def select(rs: ResultSet, metric: str | list[str], suites: tuple[str, ...] = (), regimes: tuple[str, ...] = ()
           ) -> pd.DataFrame:
    df = rs.cells
    if df.empty:
        return df
    metrics = [metric] if isinstance(metric, str) else metric
    out = df[df["metric"].isin(metrics)]
    if rs.kind == "runs" and suites:
        out = out[out["suite"].isin(suites)]
    if regimes:
        out = out[out["regime"].isin(regimes)]
    return out.copy()


def columns(df: pd.DataFrame, order: list[str] | None = None, variant: str | None | bool = None) -> list[Column]:
    """Distinct method columns; `variant=None` keeps plain (non-variant) cells, `False` keeps all."""
    seen: list[Column] = []
    for r in df.itertuples():
        v = None if _isnull(r.variant) else r.variant
        if variant is not False and v != variant:
            continue
        c = Column(r.method, v, None if _isnull(r.label) else r.label)
        if c not in seen:
            seen.append(c)
    if order is not None:
        rank = {m: i for i, m in enumerate(order)}
        seen = [c for c in seen if c.method in rank]
        seen.sort(key=lambda c: rank[c.method])
    else:
        # Our own method last, as the paper places it.
        seen.sort(key=lambda c: c.method == "pointaction")
    return seen


def of_column(df: pd.DataFrame, col: Column) -> pd.DataFrame:
    m = (df["method"] == col.method)
    m &= df["variant"].isna() if col.variant is None else (df["variant"] == col.variant)
    if col.label is not None and "label" in df.columns:
        m &= df["label"] == col.label
    return df[m]


def regime_average(df: pd.DataFrame, col: Column, regime: str) -> tuple[float | None, int, bool]:
    """Mean over per-task cells of the regime (the published averages are such means); the
    aggregate row only where no per-task cells exist. Returns (value, tasks averaged, aggregate?)."""
    d = of_column(df, col)
    d = d[d["regime"] == regime]
    per_task = d[~d["aggregate"].astype(bool)]
    if len(per_task):
        return float(per_task["value"].mean()), int(per_task["task"].nunique()), False
    agg = d[d["aggregate"].astype(bool)]
    if len(agg):
        return float(agg["value"].iloc[0]), 0, True
    return None, 0, False


def cell_value(df: pd.DataFrame, col: Column, task: str, regime: str) -> float | None:
    d = of_column(df, col)
    d = d[(d["task"] == task) & (d["regime"] == regime)]
    return float(d["value"].iloc[0]) if len(d) else None


def short_task(task: str) -> str:
    return task.split("/", 1)[-1]


def success_interval(df: pd.DataFrame, col: Column, regime: str, tasks: list[str] | None = None
                     ) -> tuple[float, float] | None:
    """The Wilson 95 % interval (in %) of a column's successes pooled over its per-task cells of a regime
    (of `tasks`, where given); None where the cells carry no episode counts (the paper's)."""
    from harness.stats import wilson_interval

    d = of_column(df, col)
    d = d[(d["regime"] == regime) & ~d["aggregate"].astype(bool)]
    if tasks is not None:
        d = d[d["task"].isin(tasks)]
    if not len(d) or "successes" not in d.columns or d["successes"].isna().any() or d["n"].isna().any():
        return None
    lo, hi = wilson_interval(int(d["successes"].sum()), int(d["n"].sum()))
    return 100 * lo, 100 * hi
