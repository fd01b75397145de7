"""Results as cells: the grain every table, comparison and check works at.

A cell is one (method, variant, task, regime, metric) value with its count. Run folders are turned
into cells from their episodes (success rate per cell; mean of each logged metric); the paper's
results set (`results/paper/`) stores cells directly, at the grain the paper published them:
per-task cells where it gives them, `aggregate: true` rows where it gives only an average.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

from harness.core.errors import HarnessError, StoreError
from harness.store import EPISODES, MANIFEST, REQUIRED_COLUMNS, load_runs, read_jsonl, read_jsonl_lines, \
    read_manifest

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

    rows = []
    groups, fvd = _episode_groups(run_dirs)
    for base, g in groups:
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
    rows += fvd
    return pd.DataFrame(rows, columns=list(dict.fromkeys(
        ["source", *KEY, "value", "n", "successes", "aggregate", *OPTIONAL])))


GROUP_KEYS = ["run_id", "suite", "suite_version", "profile", "method", "variant", "label", "task", "regime"]


def _episode_groups(run_dirs: list[Path]):
    """([(cell keys, the cell's episodes)], FVD rows): the episodes of every run folder grouped by
    GROUP_KEYS in order of first appearance, each group a frame of load_runs' columns (success, steps,
    metrics.*; only those, from _fast_episodes). If any folder is not plainly a file the store wrote, all
    are read by load_runs (and so refused with its file-and-line errors)."""
    fast = []
    for d in run_dirs:
        try:
            got = _fast_episodes(Path(d))
        except Exception:  # anything unexpected (a pyarrow error included): the exact reader decides
            got = None
        if got is None:
            break
        fast.append(got)
    else:
        if fast:
            try:
                return _groups_of_fast(fast), _fvd_rows([d for d, f in zip(run_dirs, fast) if f["i3d"]])
            except _NotFast:
                pass
    df = load_runs(run_dirs)
    return _groups_of(df), _fvd_rows(run_dirs)


def _groups_of(df, keys: list[str] = GROUP_KEYS):
    """(cell keys, episodes) of each group of an episodes frame, in order of first appearance."""
    for k in keys:
        if k not in df.columns:
            df[k] = None
    for key, g in df.groupby(keys, dropna=False, sort=False):
        yield dict(zip(keys, [None if (isinstance(x, float) and math.isnan(x)) else x for x in key])), g


class _NotFast(Exception):
    """_fast_episodes' grouping disagrees with pandas': read the folders the long way."""


def _groups_of_fast(fast: list[dict]) -> list[tuple[dict, object]]:
    """_groups_of over the folders' frames, with the grouping already done per folder (by pyarrow). The
    keys come from pandas' own groupby over one row per group (the first): the same uniques, so the same
    key values and types, as over every episode."""
    import numpy as np
    import pandas as pd

    many = len(fast) > 1
    values = pd.concat([f["values"] for f in fast], ignore_index=True) if many else fast[0]["values"]
    firsts = pd.concat([f["firsts"] for f in fast], ignore_index=True) if many else fast[0]["firsts"]
    members, offset = [], 0
    for f in fast:
        members += [m + offset for m in f["members"]]
        offset += len(f["values"])
    keyed = list(_groups_of(firsts))
    if len(keyed) != len(members) or any(len(g) != 1 or g.index[0] != i for i, (_, g) in enumerate(keyed)):
        raise _NotFast  # two of pyarrow's groups are one group to pandas
    return [(base, values.take(np.asarray(m))) for (base, _), m in zip(keyed, members)]


# _fast_episodes reads episodes.jsonl with pyarrow's JSON reader (C++) and groups the episodes with pyarrow,
# instead of a json.loads per line, pandas.json_normalize and a pandas groupby over every column: 1,000,000
# rows (700 MB) in ~12 s on 2 shared cores, ~80 % of it pyarrow's parse, where the long way takes ~2 minutes
# (benchmarks/bench_tables.py). The cells it gives are those of load_runs' frame, equal to the last bit
# (tests/test_bench_compute.py), and it reads only a file whose every line is plainly one JSON object of a
# valid record: anything else (a blank, torn-off-inside or hand-edited line, a bad type, a repeated unit, a
# record of another run, a success of null: world-model and replay runs) returns None, and load_runs reads
# the folder and refuses it as it always has.
_LONG_LINE = 1500  # bytes; a shorter line nests at most 750 deep (json's limit: ~1000) and has no 4,300-digit int
_SCAN_BLOCK = 1 << 20  # the byte scans run block by block, each block's checks while it is in cache
# What pyarrow's parser (RapidJSON, NaN and Inf allowed) reads and json.loads refuses: Inf, -Inf, -NaN.
_NOT_PYTHON_JSON = re.compile(rb"Inf(?!inity)|-NaN")


def _fast_episodes(run_dir: Path) -> dict | None:
    """A run folder's episodes for _groups_of_fast, or None where load_runs must read it: {"values": frame of
    success, steps and metrics.* (load_runs' dtypes), "firsts": frame of GROUP_KEYS at each group's first
    row, "members": each group's rows, "i3d": whether a record may have saved I3D features}."""
    import numpy as np
    import pandas as pd
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.json as pj

    ep, man = run_dir / EPISODES, run_dir / MANIFEST
    if not ep.is_file():
        return None
    manifest = read_manifest(man) if man.is_file() else None
    data = ep.read_bytes()
    end = data.rfind(b"\n") + 1  # a last line without its newline is a torn tail: read_jsonl_lines drops it
    # ASCII (what json.dumps writes): valid UTF-8, and no whitespace but JSON's. No "\r": text mode would
    # end a line there.
    if end == 0 or not data.isascii():
        return None
    a = np.frombuffer(data, np.uint8)
    newlines = []
    for s in range(0, len(data), _SCAN_BLOCK):
        e = min(len(data), s + _SCAN_BLOCK)
        if data.find(b"\r", s, e) >= 0:
            return None
        if (data.find(b"I", s, e) >= 0 or data.find(b"N", s, e) >= 0) and \
                _NOT_PYTHON_JSON.search(data, s, min(len(data), e + 8)):
            return None
        newlines.append(np.flatnonzero(a[s:e] == 10) + s)
    ends = np.concatenate(newlines)
    starts = np.concatenate(([0], ends[:-1] + 1))
    # Each line one object: it opens with "{" and closes with "}" (so no line is blank or continues another;
    # a line of two objects shows as more rows than lines, below).
    if (a[starts] != ord("{")).any() or (a[ends - 1] != ord("}")).any():
        return None
    for i in np.flatnonzero(ends - starts > _LONG_LINE):
        json.loads(data[starts[i]:ends[i]])  # what only json.loads can say of a long line (nesting, digits)
    table = pj.read_json(pa.BufferReader(pa.py_buffer(data).slice(0, end)))
    n = table.num_rows
    if n != len(ends):
        return None
    schema = table.schema
    names = schema.names
    if "run_id" in names or any(c.startswith("metrics.") for c in names):
        return None  # load_runs' own run_id column, or a metric column json_normalize would make of a key
    kinds = {str: pa.string(), int: pa.int64(), bool: pa.bool_()}
    for col, typ in REQUIRED_COLUMNS.items():
        if col not in names or schema.field(col).type != kinds[typ] or table.column(col).null_count:
            return None
    if pc.count_distinct(table.column("unit_id")).as_py() != n:
        return None
    for key in ("suite", "suite_version", "profile"):  # store._check_belongs
        if manifest and key in manifest and key in names:
            col = table.column(key)
            if col.null_count or any(v != manifest[key] for v in pc.unique(col).to_pylist()):
                return None

    values = {"success": table.column("success").to_pandas(), "steps": table.column("steps").to_pandas()}
    if "metrics" in names:
        mtype = schema.field("metrics").type
        if pa.types.is_struct(mtype):
            fields = [mtype.field(i) for i in range(mtype.num_fields)]
            if any(not (f.type in (pa.int64(), pa.float64()) or pa.types.is_null(f.type)) for f in fields):
                return None  # a bool, string or nested metric: store._check_metrics refuses it
            for f, col in zip(fields, table.column("metrics").flatten()):
                values[f"metrics.{f.name}"] = (pd.Series([None] * n, dtype=object) if pa.types.is_null(f.type)
                                               else col.to_pandas())
        elif not pa.types.is_null(mtype):
            return None

    # Groups: one code per row over the key columns present (strings, integers or all null: grouping by
    # their bytes is grouping by their values), in order of first appearance.
    present = [k for k in GROUP_KEYS[1:] if k in names]
    code = np.zeros(n, np.int64)
    for key in present:
        col = table.column(key)
        if pa.types.is_null(col.type):
            continue
        if not (pa.types.is_string(col.type) or pa.types.is_int64(col.type)):
            return None
        enc = pc.dictionary_encode(col.combine_chunks())
        idx = enc.indices.fill_null(len(enc.dictionary)).to_numpy().astype(np.int64)
        card = len(enc.dictionary) + 1
        if int(code.max()) >= (1 << 62) // card:
            code = np.unique(code, return_inverse=True)[1].astype(np.int64)
        code = code * card + idx
    uniq, first, inverse = np.unique(code, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    gid = rank[inverse.reshape(-1)]
    members = np.split(np.argsort(gid, kind="stable"), np.cumsum(np.bincount(gid))[:-1])
    firsts = table.select(present).take(pa.array(first[order]))
    keys = {"run_id": pd.Series([run_dir.name] * len(order), dtype="str")}
    for key in present:
        col = firsts.column(key)
        if pa.types.is_int64(col.type) and table.column(key).null_count:
            col = col.cast(pa.float64())  # json_normalize's dtype for integers with gaps
        keys[key] = col.to_pandas()
    i3d = False
    if "i3d" in names:
        col = table.column("i3d")
        i3d = not pa.types.is_null(col.type) and (not pa.types.is_boolean(col.type) or bool(pc.any(col).as_py()))
    return {"values": pd.DataFrame(values), "firsts": pd.DataFrame(keys), "members": members, "i3d": i3d}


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
