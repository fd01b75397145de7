"""The results store: one folder per run.

    results/runs/<run_id>/
      manifest.json        written first, atomically: what the run is and where it came from
      invocations.jsonl    one line per command that worked on the run (first run and resumes)
      episodes.jsonl       append-only, one fsynced JSON line per finished unit
      errors.jsonl         units that raised (not episodes: they stay pending and rerun)
      trainings.jsonl      each training unit as it finished: what it fitted on and the parts it used
      artifacts/           checkpoints, recordings, pictures

Resume: a unit whose id is already in episodes.jsonl is skipped. A line cut off by a kill (no
trailing newline) is dropped on open, so its unit reruns; nothing is ever duplicated.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path
from typing import Any, Iterable

from harness.core.errors import StoreError

MANIFEST = "manifest.json"
EPISODES = "episodes.jsonl"
ERRORS = "errors.jsonl"
TRAININGS = "trainings.jsonl"
INVOCATIONS = "invocations.jsonl"
MANIFESTS = "manifests.jsonl"  # the manifests a run had before `--extend` grew it, oldest first
# The keys that say which run a folder holds: a resume must match them exactly.
# unit_ids_hash changes when a method or task version changes the units: such a folder's records
# would no longer match the plan, so it is refused rather than mixed.
IDENTITY_KEYS = ("suite", "suite_version", "suite_sha256", "profile", "unit_ids_hash")
EXTENDABLE = {"suite_sha256", "unit_ids_hash"}  # what `--extend` may change: the file, not the suite or profile
REQUIRED_COLUMNS = {"unit_id": str, "method": str, "label": str, "task": str, "regime": str,
                    "seed": int, "success": bool, "steps": int}


def _fsync_write_line(fh, obj: dict) -> None:
    fh.write(json.dumps(obj, sort_keys=True, default=_json_default) + "\n")
    fh.flush()
    os.fsync(fh.fileno())


def _json_default(x: Any):
    if hasattr(x, "tolist"):
        return x.tolist()
    if hasattr(x, "item"):
        return x.item()
    return str(x)


def write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=2, sort_keys=True, default=_json_default)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _repair_torn_tail(path: Path) -> int:
    """Cut a partial last line (a write interrupted by a kill). Returns the bytes removed."""
    if not path.exists() or path.stat().st_size == 0:
        return 0
    data = path.read_bytes()
    if data.endswith(b"\n"):
        return 0
    keep = data.rfind(b"\n") + 1  # 0 when the only line is the torn one
    with open(path, "rb+") as fh:
        fh.truncate(keep)
        fh.flush()
        os.fsync(fh.fileno())
    return len(data) - keep


def read_jsonl(path: Path) -> list[dict]:
    out = []
    if not path.exists():
        return out
    with open(path) as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            if not line.endswith("\n"):
                break  # torn tail from a kill: not a finished record
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise StoreError(f"{path}: line {lineno} is not valid JSON ({e}); "
                                 "the run folder is corrupt: restore it or move that line out") from None
    return out


class RunStore:
    """Owns one run folder. Only one process writes to it at a time (an exclusive lock)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.artifacts = self.root / "artifacts"
        self._lock_fh = None
        self._episodes_fh = None
        self._done: dict[str, dict] = {}

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def open(cls, root: Path, manifest: dict, invocation: dict, extend: set[str] | None = None) -> "RunStore":
        """Create or resume the run folder `root`. `extend`: the unit ids of a plan that grows the folder's
        run (its suite file edited to add methods, tasks or seeds, same suite, version and profile): allowed
        only when every unit already logged is one of them; the old manifest is kept in manifests.jsonl."""
        store = cls(root)
        store.root.mkdir(parents=True, exist_ok=True)
        store._lock()
        path = store.root / MANIFEST
        extended, dropped = None, 0
        if path.exists():
            old = json.loads(path.read_text())
            diff = {k: (old.get(k), manifest.get(k)) for k in IDENTITY_KEYS if old.get(k) != manifest.get(k)}
            if diff and extend is not None and set(diff) <= EXTENDABLE:
                dropped = _repair_torn_tail(store.root / EPISODES)
                extended = store._check_extension(old, extend)
            elif diff:
                store.close()
                said = "; ".join(f"{k}: folder has {a!r}, command asks {b!r}" for k, (a, b) in diff.items())
                hint = (" (--extend grows a run only within one suite name, version and profile)"
                        if extend is not None else
                        "; --extend adds the units of an edited suite file to it, keeping what is logged")
                raise StoreError(f"{store.root} holds a different run ({said}). Resume it with the "
                                 f"same suite file and profile, or pass another --out{hint}")
        else:
            write_json_atomic(path, manifest)
        store.artifacts.mkdir(exist_ok=True)
        dropped += _repair_torn_tail(store.root / EPISODES)
        if extended is not None:
            with open(store.root / MANIFESTS, "a") as fh:
                _fsync_write_line(fh, extended)
            write_json_atomic(path, manifest)
        with open(store.root / INVOCATIONS, "a") as fh:
            _fsync_write_line(fh, {**invocation, "torn_bytes_dropped": dropped,
                                   **({"extended_from": extended["suite_sha256"]} if extended else {})})
        store._load_done()
        store._episodes_fh = open(store.root / EPISODES, "a")
        return store

    def _check_extension(self, old: dict, unit_ids: set[str]) -> dict:
        """The old manifest, once every logged unit is known to be in the new plan; else StoreError."""
        self._load_done()
        stray = sorted(set(self._done) - unit_ids)
        self._done = {}
        if stray:
            self.close()
            raise StoreError(f"{self.root}: --extend refused: {len(stray)} logged unit(s) are not in the new plan "
                             f"(e.g. {stray[0]}); the edit changed what they are, not only added units. "
                             "Pass another --out")
        return old

    def _lock(self) -> None:
        self._lock_fh = open(self.root / ".lock", "a+")
        try:
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_fh.close()
            raise StoreError(f"{self.root} is being written by another harness process; "
                             "wait for it to finish or use another --out") from None

    def _load_done(self) -> None:
        path = self.root / EPISODES
        for lineno, rec in enumerate(read_jsonl(path), 1):
            uid = rec.get("unit_id")
            if not isinstance(uid, str):
                raise StoreError(f"{path}: line {lineno} has no unit_id")
            if uid in self._done:
                raise StoreError(f"{path}: line {lineno} repeats unit {uid}; the log was edited by hand")
            self._done[uid] = rec

    # -- use -------------------------------------------------------------------------------
    @property
    def manifest(self) -> dict:
        return json.loads((self.root / MANIFEST).read_text())

    def done_ids(self) -> set[str]:
        return set(self._done)

    def records(self) -> list[dict]:
        return list(self._done.values())

    def append(self, record: dict) -> None:
        uid = record["unit_id"]
        if uid in self._done:
            raise StoreError(f"unit {uid} is already logged in {self.root / EPISODES}")
        _fsync_write_line(self._episodes_fh, record)
        self._done[uid] = record

    def log_error(self, record: dict) -> None:
        with open(self.root / ERRORS, "a") as fh:
            _fsync_write_line(fh, {**record, "time": time.time()})

    def log_training(self, record: dict) -> None:
        """A finished training unit's provenance (its trained.json less timings): the training set, the
        corpus and the cached parts by name, so a committed run names them without its checkpoints."""
        with open(self.root / TRAININGS, "a") as fh:
            _fsync_write_line(fh, {**record, "time": time.time()})

    def close(self) -> None:
        if self._episodes_fh:
            self._episodes_fh.close()
            self._episodes_fh = None
        if self._lock_fh:
            fcntl.flock(self._lock_fh, fcntl.LOCK_UN)
            self._lock_fh.close()
            self._lock_fh = None

    def __enter__(self) -> "RunStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def validate_records(path: Path, records: Iterable[dict]) -> list[dict]:
    """Check the columns every table relies on; name the file and line of the first bad one."""
    seen: dict[str, int] = {}
    out = []
    for lineno, rec in enumerate(records, 1):
        for col, typ in REQUIRED_COLUMNS.items():
            if col not in rec:
                raise StoreError(f"{path}: record {lineno} has no '{col}' column")
            val = rec[col]
            ok = isinstance(val, bool) if typ is bool else (isinstance(val, typ) and not isinstance(val, bool))
            if col == "success" and val is None and (rec.get("capability") == "world_model"
                                                     or rec.get("regime") == "replay"):
                ok = True  # a generated 4D rollout, or a chunk scored on a recording: scores, no success
            if not ok:
                raise StoreError(f"{path}: record {lineno}: '{col}' should be {typ.__name__}, got {val!r}")
        if rec["unit_id"] in seen:
            raise StoreError(f"{path}: record {lineno} repeats unit {rec['unit_id']} "
                             f"(first at record {seen[rec['unit_id']]})")
        seen[rec["unit_id"]] = lineno
        out.append(rec)
    return out


def load_runs(paths: Iterable[Path]):
    """Read one or more run folders into one pandas DataFrame (a `run_id` column tells them apart)."""
    import pandas as pd

    frames = []
    for p in paths:
        p = Path(p)
        ep = p / EPISODES
        if not ep.exists():
            raise StoreError(f"{p}: no {EPISODES}; is this a run folder (results/runs/<run_id>)?")
        recs = validate_records(ep, read_jsonl(ep))
        df = pd.json_normalize(recs) if recs else pd.DataFrame(columns=list(REQUIRED_COLUMNS))
        df.insert(0, "run_id", p.name)
        frames.append(df)
    if not frames:
        raise StoreError("no run folders given")
    return pd.concat(frames, ignore_index=True)
