"""Real-robot trial logs: an operator's CSV, checked line by line and ingested into a run folder.

A lab that runs a policy on its own arm writes one CSV row per trial:

    arm,task,method,trial,success,operator,notes
    xarm7,Lift,pointaction,0,1,ana,
    xarm7,Lift,pointaction,1,fail,ana,gripper slipped

`ingest_trials` turns the rows into episode records of suite `real-replay`, regime `real` (task
`real-<arm>/<task>`), so the real-world table (harness/tables/realworld.py) regenerates from them.
Each trial's unit id hashes (arm, task, method, label, trial): ingesting the same CSV again adds
nothing, a CSV with more rows adds only those, and a row that would change a logged trial's outcome,
or drop a logged trial, is refused (the log is append-only).
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io
import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

from harness import provenance
from harness.core.errors import ConfigError, StoreError
from harness.core.identity import short_hash
from harness.store import EPISODES, MANIFEST, RunStore, read_jsonl

SUITE = "real-replay"
PROFILE = "real"
REQUIRED = ("arm", "task", "method", "trial", "success")
OPTIONAL = ("label", "operator", "date", "notes", "duration_s")
TRIAL_COLUMNS = {"required": REQUIRED, "optional": OPTIONAL}
NOTE_COLUMNS = ("operator", "date", "notes")  # kept on the record under `trial`, not used by any table
KEY = ("arm", "task", "method", "label", "trial")  # what a trial is: its unit id hashes these

SUCCESS_VALUES = {"1": True, "true": True, "yes": True, "success": True,
                  "0": False, "false": False, "no": False, "fail": False}
SUCCESS_HELP = "one of 1/0/true/false/yes/no/success/fail (any case)"
ARM_RE = re.compile(r"[a-z0-9][a-z0-9_-]*")
METHOD_RE = re.compile(r"[a-z0-9][a-z0-9._-]*")
TRIAL_RE = re.compile(r"[0-9]+")  # not \d: that also takes other scripts' digits
MAX_SHOWN = 20  # problems listed in one error; the rest are counted
EXAMPLE_ROW = "xarm7,Lift,pointaction,0,1"


@dataclass(frozen=True)
class IngestSummary:
    run_dir: Path
    added: int  # trials appended by this ingest
    already_logged: int  # trials of the CSV the folder held before
    total: int  # trials in the CSV (= records in the folder afterwards)


# -- reading -------------------------------------------------------------------------------------
def read_trials(path: Path) -> list[dict]:
    """The CSV's trials, validated, one dict per row with the KEY fields, `success` (bool),
    `duration_s` (float or None), the note columns present, and `line` (its first line in the file).
    Raises ConfigError naming the file, line, column, value and the fix."""
    path = Path(path)
    # Blank records (",,,," tails a spreadsheet leaves, empty lines) are no trials.
    rows = [(n, cells) for n, cells in _read_rows(path) if any(c.strip() for c in cells)]
    if not rows:
        raise ConfigError(f"{path}: the file is empty; its first line must be a header such as "
                          f"{','.join(REQUIRED)} (optional columns: {', '.join(OPTIONAL)})")
    header_line, header = rows[0]
    columns = _check_header(path, header_line, header)
    body = rows[1:]
    if not body:
        raise ConfigError(f"{path}: line {header_line} is a header but no trial follows it; add one row "
                          f"per trial, e.g. {EXAMPLE_ROW}")
    problems: list[str] = []
    trials = []
    for lineno, cells in body:
        trial = _parse_row(lineno, cells, columns, problems)
        if trial is not None:
            trials.append(trial)
    _check_duplicates(trials, problems)
    if problems:
        raise ConfigError(_problems_message(path, problems))
    return trials


def _read_rows(path: Path) -> list[tuple[int, list[str]]]:
    """(first line of the record, its cells) for every CSV record; csv and decoding errors as ConfigError."""
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "does not exist"
        raise ConfigError(f"{path} {what}; pass the trial log CSV (one row per trial)")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")  # a BOM, as spreadsheets write one, is dropped
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1  # decoded whole, so the bad byte's line is known
        raise ConfigError(f"{path}: line {line} is not UTF-8 text (byte {data[e.start]:#04x}); save the "
                          "file as 'CSV UTF-8'") from None
    rows = []
    line = 0
    try:
        # newline="": the csv module splits records itself (a quoted cell may hold line breaks).
        reader = csv.reader(io.StringIO(text, newline=""), strict=True)
        for cells in reader:
            rows.append((line + 1, cells))
            line = reader.line_num
    except csv.Error as e:
        raise ConfigError(f"{path}: line {line + 1}: not valid CSV ({e}); a cell holding a comma or a "
                          'quote must be quoted, with inner quotes doubled ("a ""b"" c")') from None
    return rows


def _check_header(path: Path, lineno: int, header: list[str]) -> dict[str, int]:
    """The header's columns -> their positions; one ConfigError listing every header problem."""
    names = [h.strip().lower() for h in header]  # "Success" in a spreadsheet's header means success
    known = REQUIRED + OPTIONAL
    problems = []
    positions: dict[str, int] = {}
    for i, name in enumerate(names):
        where = f"column {_letter(i)}"
        if not name:
            problems.append(f"{where} has no name (a trailing comma?); name it or delete the column")
        elif name in positions:
            problems.append(f"{where}: '{name}' is also column {_letter(positions[name])}; keep one")
        elif name not in known:
            near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
            hint = f"did you mean '{near[0]}'?" if near else f"known columns: {', '.join(known)}"
            problems.append(f"{where}: unknown column '{name}' ({hint})")
        else:
            positions[name] = i
    missing = [c for c in REQUIRED if c not in positions]
    if missing:
        problems.append(f"missing required column(s) {', '.join(missing)}")
    if problems:
        found = ", ".join(repr(h.strip()) for h in header)
        raise ConfigError(f"{path}: line {lineno} (header): " + "; ".join(problems)
                          + f". Columns found: {found}. The header must name {', '.join(REQUIRED)} "
                          f"(optional: {', '.join(OPTIONAL)})")
    return positions


def _letter(i: int) -> str:
    """A spreadsheet's column letter (0 -> A, 26 -> AA): where an operator looks for the cell."""
    s = ""
    i += 1
    while i:
        i, r = divmod(i - 1, 26)
        s = chr(65 + r) + s
    return s


def _parse_row(lineno: int, cells: list[str], columns: dict[str, int], problems: list[str]) -> dict | None:
    """One row as a trial, or None after adding its problems (every bad cell, not only the first)."""
    if len(cells) != len(columns):
        extra = "an extra comma? quote a value that holds a comma" if len(cells) > len(columns) else \
            "a missing comma? leave an optional cell empty but keep its comma"
        problems.append(f"line {lineno}: {len(cells)} cells, the header has {len(columns)} ({extra})")
        return None
    raw = {name: cells[i].strip() for name, i in columns.items()}
    before = len(problems)

    def bad(col: str, msg: str) -> None:
        problems.append(f"line {lineno}, column '{col}' ({_letter(columns[col])}): {msg}; got {raw[col]!r}")

    for col in REQUIRED:
        if not raw[col]:
            problems.append(f"line {lineno}, column '{col}' ({_letter(columns[col])}): empty; every trial "
                            f"needs its {col}")
    out = {"line": lineno}
    for col, parse in _PARSERS.items():
        if raw.get(col):
            value, err = parse(raw[col])
            if err:
                bad(col, err)
            out[col] = value
    out["label"] = raw.get("label") or out.get("method")
    out["duration_s"] = out.get("duration_s")
    for col in NOTE_COLUMNS:
        if col in raw:
            out[col] = raw[col] or None
    return out if len(problems) == before else None


def _arm(v: str) -> tuple[str, str | None]:
    if v.startswith("real-"):
        return v, f"write the arm without 'real-' (e.g. {v[5:]!r}); the harness names the task real-<arm>/<task>"
    if not ARM_RE.fullmatch(v):
        return v, "arm must be lowercase letters, digits, '-' or '_' (e.g. xarm7, yam)"
    return v, None


def _task(v: str) -> tuple[str, str | None]:
    if "/" in v:
        return v, f"task must not contain '/' (the arm is its own column); e.g. {v.rsplit('/', 1)[-1]!r}"
    return v, None


def _method(v: str) -> tuple[str, str | None]:
    if not METHOD_RE.fullmatch(v):
        fix = f" (e.g. {re.sub(r'[^a-z0-9._-]+', '-', v.lower()).strip('-._')!r})" if v.strip("-._") else ""
        return v, f"method must be lowercase letters, digits, '-', '_' or '.'{fix}; the display name goes in 'label'"
    return v, None


def _trial(v: str) -> tuple[int | None, str | None]:
    if not TRIAL_RE.fullmatch(v):
        return None, "trial must be a whole number >= 0 (0, 1, 2, ...)"
    return int(v), None


def _success(v: str) -> tuple[bool | None, str | None]:
    ok = SUCCESS_VALUES.get(v.lower())
    return ok, None if ok is not None else f"success must be {SUCCESS_HELP}"


def _duration(v: str) -> tuple[float | None, str | None]:
    try:
        x = float(v)
    except ValueError:
        x = math.nan
    if not math.isfinite(x) or x < 0:
        return None, "duration_s must be a number of seconds >= 0 (e.g. 42.5), or empty"
    return x, None


_PARSERS = {"arm": _arm, "task": _task, "method": _method, "trial": _trial, "success": _success,
            "duration_s": _duration}


def _check_duplicates(trials: list[dict], problems: list[str]) -> None:
    """Two rows of one (arm, task, method, label, trial) would be one unit: name both lines."""
    first: dict[tuple, int] = {}
    for t in trials:
        key = tuple(t[k] for k in KEY)
        if key in first:
            problems.append(f"line {t['line']}, column 'trial': trial {t['trial']} of {_describe(t)} is "
                            f"already on line {first[key]}; number each trial once (or delete the repeat)")
        else:
            first[key] = t["line"]


def _describe(t: dict) -> str:
    label = "" if t["label"] == t["method"] else f" (label {t['label']!r})"
    return f"{t['arm']}/{t['task']} {t['method']}{label}"


def _problems_message(path: Path, problems: list[str]) -> str:
    if len(problems) == 1:
        return f"{path}: {problems[0]}"
    shown = problems[:MAX_SHOWN]
    more = f"\n  ... and {len(problems) - MAX_SHOWN} more" if len(problems) > MAX_SHOWN else ""
    return f"{path}: {len(problems)} problems:\n  " + "\n  ".join(shown) + more


# -- ingesting -----------------------------------------------------------------------------------
def unit_id(t: dict) -> str:
    """A trial's unit id: the same row always gets the same id, so re-ingesting adds nothing."""
    return short_hash([t[k] for k in KEY], 24)


def trial_record(t: dict, suite_version: int) -> dict:
    """The episode record of one trial, in the columns the store and the tables read."""
    return {
        "unit_id": unit_id(t), "suite": SUITE, "suite_version": suite_version, "profile": PROFILE,
        "method": t["method"], "label": t["label"], "variant": None,
        "task": f"real-{t['arm']}/{t['task']}", "robot": t["arm"], "simulator": "real", "regime": "real",
        "seed": t["trial"], "episode": t["trial"], "success": t["success"], "steps": 0,
        "failure": None if t["success"] else "trial failed",
        "wall_s": t["duration_s"] or 0.0, "timings": {},
        "trial": {k: t[k] for k in NOTE_COLUMNS if k in t},
    }


def _manifest(csv_path: Path, out: Path, sha: str, records: list[dict], suite_version: int) -> dict:
    methods = list(dict.fromkeys((r["method"], r["label"]) for r in records))
    return {
        "schema": 1, "run_id": Path(out).resolve().name, "created": time.time(),
        "suite": SUITE, "suite_version": suite_version,
        # The CSV stands in for a suite file: a changed CSV is an extension of the run (RunStore.open).
        "suite_sha256": sha,
        "profile": PROFILE, "capability": "policy", "source": "operator trials",
        "trials_csv": {"path": str(csv_path.resolve()), "sha256": sha, "trials": len(records)},
        "methods": [{"method": m, "label": lab, "config": {}} for m, lab in methods],
        "regimes": ["real"],
        # Not "tasks": the tables' source note reads that key as simulator tasks.
        "real_tasks": list(dict.fromkeys(r["task"] for r in records)),
        "units": len(records), "unit_ids_hash": short_hash(sorted(r["unit_id"] for r in records)),
        "provenance": provenance.collect(),
    }


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _check_folder(out: Path, manifest: dict) -> None:
    """Refuse, before anything is written, a folder that holds another kind of run or isn't a run folder."""
    if out.exists() and not out.is_dir():
        raise StoreError(f"{out} is a file; pass a folder for the run (--out DIR)")
    man = out / MANIFEST
    if not man.is_file():
        if out.is_dir() and any(out.iterdir()):
            raise StoreError(f"{out} is not empty and holds no {MANIFEST}: not a run folder; pass a new "
                             "or empty --out, or the folder of an earlier ingest")
        return
    old = json.loads(man.read_text())
    diff = [f"{k}: folder has {old.get(k)!r}, this ingest writes {manifest[k]!r}"
            for k in ("suite", "suite_version", "profile") if old.get(k) != manifest[k]]
    if diff:
        raise StoreError(f"{out} holds a different run ({'; '.join(diff)}); ingest into another --out, "
                         "or with the folder's suite_version")


def _check_logged(out: Path, csv_path: Path, logged: dict[str, dict], records: list[dict],
                  trials: list[dict]) -> None:
    """The log is append-only: a CSV may add trials, not change a logged outcome or drop a logged trial."""
    ours = {r["unit_id"]: (r, t) for r, t in zip(records, trials)}
    for uid, old in logged.items():
        if uid not in ours:
            raise StoreError(
                f"{out}: trial {old.get('seed')} of {old.get('task')} {old.get('method')} (label "
                f"{old.get('label')!r}) is logged but no row of {csv_path} has it; records are append-only: "
                "put the row back, or ingest this CSV into another --out")
        new, t = ours[uid]
        if old.get("success") != new["success"]:
            raise StoreError(
                f"{csv_path}: line {t['line']}, column 'success': trial {t['trial']} of {_describe(t)} is "
                f"logged in {out / EPISODES} with success={old.get('success')}, the CSV now says "
                f"success={new['success']}; records are append-only: restore the logged value, or ingest "
                "the corrected CSV into another --out")


def ingest_trials(csv_path: Path, out: Path, suite_version: int = 1) -> IngestSummary:
    """Write or extend the run folder `out` with the CSV's trials; returns what was added."""
    csv_path, out = Path(csv_path), Path(out)
    trials = read_trials(csv_path)
    records = [trial_record(t, suite_version) for t in trials]
    sha = _sha256(csv_path)
    manifest = _manifest(csv_path, out, sha, records, suite_version)
    _check_folder(out, manifest)
    # Checked before open as well as after: RunStore.open rewrites the manifest of an extended run,
    # and a refused ingest must leave the folder as it was.
    logged = {r["unit_id"]: r for r in read_jsonl(out / EPISODES) if isinstance(r.get("unit_id"), str)}
    _check_logged(out, csv_path, logged, records, trials)
    invocation = {**provenance.invocation(), "ingest": {"csv": str(csv_path.resolve()), "sha256": sha}}
    ids = {r["unit_id"] for r in records}
    # `extend`: a CSV with more rows changes the manifest's csv hash and unit set; RunStore allows
    # that only when every logged unit is still in the CSV (it checks under its lock).
    with RunStore.open(out, manifest, invocation, extend=ids) as store:
        done = {r["unit_id"]: r for r in store.records()}
        _check_logged(out, csv_path, done, records, trials)  # another ingest may have run in between
        new = [r for r in records if r["unit_id"] not in done]
        for r in new:
            store.append(r)
    return IngestSummary(run_dir=out, added=len(new), already_logged=len(records) - len(new),
                         total=len(records))


def ingest_command(csv_path: Path, out: Path) -> int:
    """`harness ingest-trials CSV --out DIR`: ingest and say in one line what happened and what's next."""
    s = ingest_trials(Path(csv_path), Path(out))
    print(f"ingested {s.total} trial(s) from {csv_path}: {s.added} new, {s.already_logged} already logged, "
          f"in {s.run_dir}; build the tables with: harness tables --source {out}")
    return 0
