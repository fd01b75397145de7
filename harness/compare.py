"""`harness compare RUN --against paper`: each of our cells beside the paper's, with intervals.

A run's method meets a paper column through its `paper_key`, a task meets a paper task through its
`paper_task`. Where tasks do not map one to one, the regime averages are set side by side. Our
numbers keep our labels (stand-ins say so); the paper's keep the paper's names.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.results import PAPER_DIR, ResultSet, cells_from_runs, load_source
from harness.stats import wilson_interval


@dataclass(frozen=True)
class Side:
    name: str
    task: str
    regime: str
    value: float
    n: int | None
    low: float | None
    high: float | None


@dataclass(frozen=True)
class Pair:
    ours: Side
    paper: Side | None
    note: str = ""


def _lookup(cls_registry, name: str, attr: str):
    if name not in cls_registry:
        return None
    try:
        return getattr(cls_registry.get(name), attr, None)
    except Exception:
        return None


def _interval(k, n):
    if k is None or n is None:
        return None, None
    return wilson_interval(int(k), int(n))


def compare(run_dir: Path, against: str = "paper", paper_dir: Path = PAPER_DIR) -> list[Pair]:
    from harness.catalog import METHODS, TASKS
    from harness.tables.base import column_label

    ours = cells_from_runs([Path(run_dir)])
    ours = ours[ours["metric"] == "success_rate"]
    paper = load_source("paper", paper_dir=paper_dir).cells
    paper = paper[paper["metric"] == "success_rate"]
    pairs: list[Pair] = []
    averaged: set = set()
    for r in ours.itertuples():
        label = column_label(ResultSet("run", "runs", ours, []), r.method, r.label)[1]
        me = Side(label, r.task, r.regime, r.value, r.n, r.ci_low, r.ci_high)
        key = _lookup(METHODS, r.method, "paper_key")
        if key is None:
            pairs.append(Pair(me, None, f"method {r.method!r} has no paper counterpart"))
            continue
        ptask = _lookup(TASKS, r.task, "paper_task")
        variant = None if r.variant != r.variant else r.variant
        p = paper[(paper["method"] == key) & (paper["regime"] == r.regime)]
        p = p[p["variant"].isna()] if variant is None else p[p["variant"] == variant]
        hit = p[p["task"] == ptask] if ptask else p.iloc[0:0]
        if len(hit):
            h = hit.iloc[0]
            lo, hi = _interval(h["successes"], h["n"])
            pairs.append(Pair(me, Side(key, h["task"], h["regime"], float(h["value"]), h["n"], lo, hi)))
            continue
        if (r.method, variant, r.label, r.regime) in averaged:
            continue
        averaged.add((r.method, variant, r.label, r.regime))
        mine = ours[(ours["method"] == r.method) & (ours["label"] == r.label) & (ours["regime"] == r.regime)]
        k, n = int(mine["successes"].sum()), int(mine["n"].sum())
        lo, hi = wilson_interval(k, n)
        avg = Side(label, f"mean of {mine['task'].nunique()} tasks", r.regime, float(mine["value"].mean()), n, lo, hi)
        per_task = p[~p["aggregate"].astype(bool)]
        src = per_task if len(per_task) else p
        if not len(src):
            pairs.append(Pair(avg, None, f"the paper has no {key!r} cell in regime {r.regime!r}"))
            continue
        kk = src["successes"].sum() if src["successes"].notna().all() else None
        nn = int(src["n"].sum()) if src["n"].notna().all() else None
        plo, phi = _interval(kk, nn)
        pairs.append(Pair(avg, Side(key, f"mean of {src['task'].nunique()} tasks", r.regime,
                                    float(src["value"].mean()), nn, plo, phi), "regime averages"))
    return pairs


def _fmt(s: Side) -> str:
    ci = f" [{100 * s.low:.1f}, {100 * s.high:.1f}]" if s.low is not None else ""
    n = f" n={s.n}" if s.n is not None else ""
    return f"{100 * s.value:5.1f}%{ci}{n}"


def format_compare(pairs: list[Pair]) -> str:
    if not pairs:
        return "no success cells in the run"
    lines = []
    for p in pairs:
        left = f"{p.ours.name} | {p.ours.task} | {p.ours.regime}: {_fmt(p.ours)}"
        right = f"paper {p.paper.name} ({p.paper.task}): {_fmt(p.paper)}" if p.paper else "paper: -"
        lines.append(f"{left}   vs   {right}" + (f"   ({p.note})" if p.note else ""))
    return "\n".join(lines)
