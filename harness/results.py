"""Results as cells: the grain every table, comparison and check works at.

A cell is one (method, variant, task, regime, metric) value with its count. Run folders are turned
into cells from their episodes (success rate per cell; mean of each logged metric); the paper's
results set (`results/paper/`) stores cells directly, at the grain the paper published them:
per-task cells where it gives them, `aggregate: true` rows where it gives only an average.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from harness.core.errors import HarnessError, StoreError
from harness.store import EPISODES, MANIFEST, load_runs, read_jsonl, read_jsonl_lines, read_manifest

PAPER_DIR = Path("results/paper")
RUNS_DIR = Path("results/runs")
CELLS = "cells.jsonl"
CELL_COLUMNS = {"source": str, "method": str, "metric": str, "value": object, "aggregate": bool}
OPTIONAL = ("variant", "task", "regime", "n", "successes", "ref", "label", "note", "run_id", "suite",
            "suite_version", "profile", "ci_low", "ci_high", "mean_steps", "std")
KEY = ("method", "variant", "task", "regime", "metric")


@dataclass(frozen=True)
class ResultSet:
    name: str  # "paper", or a run id
    kind: str  # "paper" | "runs"
    cells: "object"  # pandas DataFrame of cells
    manifests: list[dict]


def _check_cell(path: Path, lineno: int, rec: dict) -> None:
    for col, typ in CELL_COLUMNS.items():
        if col not in rec:
            raise StoreError(f"{path}: row {lineno} has no '{col}' column")
        if typ is not object and not isinstance(rec[col], typ):
            raise StoreError(f"{path}: row {lineno}: '{col}' should be {typ.__name__}, got {rec[col]!r}")
    v = rec["value"]
    if not rec["metric"].startswith("hparam/"):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise StoreError(f"{path}: row {lineno}: 'value' of metric {rec['metric']!r} should be a "
                             f"finite number, got {v!r}")
    for col in ("n", "successes"):
        x = rec.get(col)
        if x is not None and (isinstance(x, bool) or not isinstance(x, int) or x < 0):
            raise StoreError(f"{path}: row {lineno}: '{col}' should be a non-negative integer, got {x!r}")
    if rec["metric"] == "success_rate" and not 0.0 <= v <= 1.0:
        raise StoreError(f"{path}: row {lineno}: success_rate {v!r} is outside [0, 1] (store fractions)")


def read_cells_file(path: Path) -> list[dict]:
    rows = []
    seen: dict[tuple, int] = {}
    for lineno, rec in read_jsonl_lines(path):
        _check_cell(path, lineno, rec)
        key = tuple(rec.get(k) for k in KEY)
        if key in seen:
            raise StoreError(f"{path}: row {lineno} repeats the cell {dict(zip(KEY, key))} "
                             f"(first at row {seen[key]})")
        seen[key] = lineno
        rows.append({**{k: None for k in OPTIONAL}, **rec})
    return rows


def cells_from_runs(run_dirs: list[Path]):
    """Episodes -> cells: success rate (with n and Wilson bounds) and the mean of each metric."""
    import pandas as pd

    from harness.stats import wilson_interval

    df = load_runs(run_dirs)
    if "variant" not in df.columns:
        df["variant"] = None
    rows = []
    keys = ["run_id", "suite", "suite_version", "profile", "method", "variant", "label", "task", "regime"]
    for k in keys:
        if k not in df.columns:
            df[k] = None
    for key, g in df.groupby(keys, dropna=False, sort=False):
        base = dict(zip(keys, [None if (isinstance(x, float) and math.isnan(x)) else x for x in key]))
        scored = g["success"].notna()  # null in world-model records: a generation has no success
        if scored.any():
            n, k = int(scored.sum()), int(g.loc[scored, "success"].astype(bool).sum())
            lo, hi = wilson_interval(k, n)
            rows.append({**base, "source": "run", "metric": "success_rate", "value": k / n, "n": n,
                         "successes": k, "aggregate": False, "ci_low": lo, "ci_high": hi,
                         "mean_steps": float(g["steps"].mean())})
        for col in [c for c in g.columns if c.startswith("metrics.")]:
            vals = g[col].dropna()
            if len(vals):
                rows.append({**base, "source": "run", "metric": col[len("metrics."):],
                             "value": float(vals.mean()), "n": int(len(vals)), "successes": None,
                             "aggregate": False, "std": float(vals.std(ddof=1)) if len(vals) > 1 else None})
    rows += _fvd_rows(run_dirs)
    return pd.DataFrame(rows, columns=list(dict.fromkeys(
        ["source", *KEY, "value", "n", "successes", "aggregate", *OPTIONAL])))


def _fvd_rows(run_dirs: list[Path]) -> list[dict]:
    """FVD cells of world-model runs that saved I3D features (a distance between sets of videos, so per
    cell, not per episode: harness/gen4d.fvd_cells)."""
    from harness.gen4d import fvd_cells

    rows = []
    for d in run_dirs:
        recs = read_jsonl(Path(d) / EPISODES)
        if not any(r.get("i3d") for r in recs):
            continue
        first = recs[0]
        for cell in fvd_cells(Path(d), recs):
            rows.append({"run_id": Path(d).name, "suite": first.get("suite"), "suite_version": first.get("suite_version"),
                         "profile": first.get("profile"), "source": "run", "successes": None, "aggregate": False,
                         **cell})
    return rows


def latest_runs(results_dir: Path = RUNS_DIR) -> list[Path]:
    """The newest run folder of each (suite, profile) under results_dir."""
    best: dict[tuple, tuple[float, Path]] = {}
    if not Path(results_dir).is_dir():
        return []
    for d in Path(results_dir).iterdir():
        m = d / MANIFEST
        if not m.is_file() or not (d / EPISODES).is_file():
            continue
        man = read_manifest(m)
        key = (man.get("suite"), man.get("profile"))
        created = man.get("created", 0)
        if (not all(isinstance(k, str) for k in key) or isinstance(created, bool)
                or not isinstance(created, (int, float))):
            raise StoreError(f"{m}: 'suite' and 'profile' should be names and 'created' a time in seconds, got "
                             f"{key[0]!r:.60}, {key[1]!r:.60}, {created!r:.60}; restore the manifest from git")
        if key not in best or created > best[key][0]:
            best[key] = (created, d)
    return [p for _, p in sorted(best.values(), key=lambda x: str(x[1]))]


def load_source(source: str, results_dir: Path = RUNS_DIR, paper_dir: Path = PAPER_DIR) -> ResultSet:
    """`paper`, `latest`, or a run folder / run id."""
    import pandas as pd

    if source == "paper":
        path = Path(paper_dir) / CELLS
        if not path.is_file():
            raise HarnessError(f"no paper results set at {path}")
        manifest = read_manifest(Path(paper_dir) / MANIFEST)
        return ResultSet("paper", "paper", pd.DataFrame(read_cells_file(path)), [manifest])
    if source == "latest":
        dirs = latest_runs(results_dir)
        if not dirs:
            raise HarnessError(f"no run folders under {results_dir}; run a suite first (harness run --suite ...)")
        return ResultSet("latest", "runs", cells_from_runs(dirs), [_manifest(d) for d in dirs])
    p = Path(source)
    if not p.is_dir():
        p = Path(results_dir) / source
    if not (p / MANIFEST).is_file():
        raise HarnessError(f"{source!r} is neither 'paper', 'latest' nor a run folder (looked for "
                           f"{source}/{MANIFEST} and {Path(results_dir) / source}/{MANIFEST})")
    if (p / CELLS).is_file() and not (p / EPISODES).is_file():
        man = _manifest(p)
        return ResultSet(p.name, "paper" if man.get("source") == "paper" else "runs",
                         pd.DataFrame(read_cells_file(p / CELLS)), [man])
    return ResultSet(p.name, "runs", cells_from_runs([p]), [_manifest(p)])


def _manifest(d: Path) -> dict:
    return read_manifest(Path(d) / MANIFEST)
