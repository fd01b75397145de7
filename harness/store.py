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

from harness.core.errors import StoreError, abridged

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
    return [rec for _, rec in read_jsonl_lines(path)]


def read_jsonl_lines(path: Path) -> list[tuple[int, dict]]:
    """(file line number, record) for each finished line; blank lines skipped, a torn last line dropped. A
    line that is not a JSON object is refused with the file and line, never skipped or half-read."""
    out = []
    if not path.exists():
        return out
    with open(path, encoding="utf-8", errors="strict") as fh:
        try:
            for lineno, line in enumerate(fh, 1):
                if not line.strip():
                    continue
                if not line.endswith("\n"):
                    break  # torn tail from a kill: not a finished record
                try:
                    rec = json.loads(line)
                except ValueError as e:  # JSONDecodeError, or an integer of more than 4,300 digits
                    raise StoreError(f"{path}: line {lineno} is not valid JSON ({e}); "
                                     "the run folder is corrupt: restore it or move that line out") from None
                except RecursionError:  # json's decoder recurses once per [ or {
                    raise StoreError(f"{path}: line {lineno} is nested too deeply to be a record; "
                                     "the run folder is corrupt: restore it or move that line out") from None
                if not isinstance(rec, dict):
                    raise StoreError(f"{path}: line {lineno} is not a JSON object (got {type(rec).__name__}); "
                                     "the run folder is corrupt: restore it or move that line out")
                out.append((lineno, rec))
        except UnicodeDecodeError as e:
            raise StoreError(f"{path}: not UTF-8 text after line {len(out)} ({e.reason}); "
                             "the run folder is corrupt: restore it") from None
    return out


def read_manifest(path: Path) -> dict:
    """A run's manifest.json; a corrupt one is refused with its path."""
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise StoreError(f"{path}: cannot read the manifest ({e.strerror or e})") from None
    except (ValueError, UnicodeDecodeError, RecursionError) as e:
        why = "nested too deeply" if isinstance(e, RecursionError) else str(e)
        raise StoreError(f"{path}: not a valid manifest ({why}); restore it from git or start another --out") from None
    if not isinstance(obj, dict):
        raise StoreError(f"{path}: not a valid manifest (a JSON object expected, got {type(obj).__name__})")
    return obj


def _write_error(path: Path, e: OSError, what: str) -> StoreError:
    """An OSError writing the run folder, as the error the CLI prints (what already is logged is kept)."""
    why = e.strerror or str(e)
    hint = {28: "free space on that disk, then run the same command again",
            30: "the folder is on a read-only file system: pass another --out"}.get(e.errno, "fix that, then rerun")
    return StoreError(f"{path}: cannot {what} ({why}); {hint} -- every unit already logged is kept")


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
        try:
            store.root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise _write_error(store.root, e, "create the run folder") from None
        store._lock()
        try:
            return store._open(manifest, invocation, extend)
        except OSError as e:
            store.close()
            raise _write_error(store.root, e, "write the run folder") from None
        except BaseException:
            store.close()
            raise

    def _open(self, manifest: dict, invocation: dict, extend: set[str] | None) -> "RunStore":
        store = self
        path = store.root / MANIFEST
        extended, dropped = None, 0
        if path.exists():
            old = read_manifest(path)
            diff = {k: (old.get(k), manifest.get(k)) for k in IDENTITY_KEYS if old.get(k) != manifest.get(k)}
            if diff and extend is not None and set(diff) <= EXTENDABLE:
                dropped = _repair_torn_tail(store.root / EPISODES)
                extended = store._check_extension(old, extend)
            elif diff:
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
            raise StoreError(f"{self.root}: --extend refused: {len(stray)} logged unit(s) are not in the new plan "
                             f"(e.g. {stray[0]}); the edit changed what they are, not only added units. "
                             "Pass another --out")
        return old

    def _lock(self) -> None:
        """An exclusive lock on the folder, held until close; the lock file names its owner's pid."""
        path = self.root / ".lock"
        try:
            self._lock_fh = open(path, "a+")
        except OSError as e:
            raise _write_error(path, e, "lock the run folder") from None
        try:
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_fh.seek(0)
            owner = self._lock_fh.read().strip() or "unknown"
            self._lock_fh.close()
            self._lock_fh = None
            raise StoreError(f"{self.root} is being written by another harness process (pid {owner}); "
                             "wait for it to finish or use another --out") from None
        try:
            self._lock_fh.seek(0)
            self._lock_fh.truncate()
            self._lock_fh.write(f"{os.getpid()}\n")
            self._lock_fh.flush()
        except OSError as e:
            self.close()
            raise _write_error(path, e, "lock the run folder") from None

    def _load_done(self) -> None:
        path = self.root / EPISODES
        manifest = self.manifest if (self.root / MANIFEST).exists() else {}
        for lineno, rec in read_jsonl_lines(path):
            uid = rec.get("unit_id")
            if not isinstance(uid, str):
                raise StoreError(f"{path}: line {lineno} has no unit_id")
            if uid in self._done:
                raise StoreError(f"{path}: line {lineno} repeats unit {uid}; the log was edited by hand")
            _check_belongs(path, lineno, rec, manifest)
            self._done[uid] = rec

    # -- use -------------------------------------------------------------------------------
    @property
    def manifest(self) -> dict:
        return read_manifest(self.root / MANIFEST)

    def done_ids(self) -> set[str]:
        return set(self._done)

    def records(self) -> list[dict]:
        return list(self._done.values())

    def append(self, record: dict) -> None:
        uid = record["unit_id"]
        if uid in self._done:
            raise StoreError(f"unit {uid} is already logged in {self.root / EPISODES}")
        if self._episodes_fh is None:
            raise StoreError(f"{self.root / EPISODES}: closed after a failed write; run the same command again")
        try:
            _fsync_write_line(self._episodes_fh, record)
        except OSError as e:
            self._drop_episodes_fh()
            raise _write_error(self.root / EPISODES, e, f"log unit {uid}") from None
        self._done[uid] = record

    def _drop_episodes_fh(self) -> None:
        """After a failed write: close the file under its buffer, so closing cannot add part of a line (a
        part already on disk is a torn tail, cut on the next open)."""
        fh, self._episodes_fh = self._episodes_fh, None
        os.close(fh.fileno())
        try:
            fh.close()
        except OSError:  # the buffer's flush onto the closed descriptor: what was to be dropped
            pass

    def log_error(self, record: dict) -> None:
        self._append_to(ERRORS, {**record, "time": time.time()}, "log an error")

    def log_training(self, record: dict) -> None:
        """A finished training unit's provenance (from its trained.json): the training set, the corpus and the
        cached parts by name, so a committed run names them without its checkpoints; and its seconds."""
        self._append_to(TRAININGS, {**record, "time": time.time()}, "log a training unit")

    def _append_to(self, name: str, record: dict, what: str) -> None:
        try:
            with open(self.root / name, "a") as fh:
                _fsync_write_line(fh, record)
        except OSError as e:
            raise _write_error(self.root / name, e, what) from None

    def close(self) -> None:
        try:
            if self._episodes_fh:
                fh, self._episodes_fh = self._episodes_fh, None
                fh.close()
        finally:
            if self._lock_fh:
                fh, self._lock_fh = self._lock_fh, None
                try:
                    fcntl.flock(fh, fcntl.LOCK_UN)
                finally:
                    fh.close()

    def __enter__(self) -> "RunStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def validate_records(path: Path, records: Iterable, manifest: dict | None = None) -> list[dict]:
    """Check the columns every table relies on, and (given the folder's manifest) that each record is of
    its run; name the file and line of the first bad one. `records`: dicts (named by their place, "record
    N"), or read_jsonl_lines' (line number, dict) pairs (named "line N")."""
    seen: dict[str, int] = {}
    out = []
    for i, item in enumerate(records, 1):
        lineno, rec = item if isinstance(item, tuple) else (i, item)
        where = f"line {lineno}" if isinstance(item, tuple) else f"record {lineno}"
        for col, typ in REQUIRED_COLUMNS.items():
            if col not in rec:
                raise StoreError(f"{path}: {where} has no '{col}' column")
            val = rec[col]
            ok = isinstance(val, bool) if typ is bool else (isinstance(val, typ) and not isinstance(val, bool))
            if col == "success" and val is None and (rec.get("capability") == "world_model"
                                                     or rec.get("regime") == "replay"):
                ok = True  # a generated 4D rollout, or a chunk scored on a recording: scores, no success
            if not ok:
                raise StoreError(f"{path}: {where}: '{col}' should be {typ.__name__}, got {val!r}")
        _check_metrics(path, where, rec.get("metrics"))
        _check_keys(path, where, rec)
        if rec["unit_id"] in seen:
            raise StoreError(f"{path}: {where} repeats unit {rec['unit_id']} (first at {seen[rec['unit_id']]})")
        _check_belongs(path, lineno, rec, manifest or {})
        seen[rec["unit_id"]] = where
        out.append(rec)
    return out


def _check_metrics(path: Path, where: str, metrics) -> None:
    """`metrics` is a mapping of names to numbers (null where a score is missing): tables average them."""
    if metrics is None:
        return
    if not isinstance(metrics, dict):
        raise StoreError(f"{path}: {where}: 'metrics' should be a mapping of names to numbers, got "
                         f"{type(metrics).__name__}")
    for name, val in metrics.items():
        if val is not None and (isinstance(val, bool) or not isinstance(val, (int, float))):
            raise StoreError(f"{path}: {where}: metric {name!r} should be a number or null, got "
                             f"{abridged(val)}; the log was edited by hand: restore that line")


# The other columns tables group episodes by (harness/results.py GROUP_KEYS), where a record has them.
GROUPING_KEYS = ("suite", "suite_version", "profile", "variant")


def _check_keys(path: Path, where: str, rec: dict) -> None:
    """Grouping columns hold a string or a number (a list or mapping cannot be grouped by), and no record
    has `run_id`: that column is the run folder's name, added when runs are read together."""
    for col in GROUPING_KEYS:
        val = rec.get(col)
        if val is not None and (isinstance(val, bool) or not isinstance(val, (str, int))):
            raise StoreError(f"{path}: {where}: '{col}' should be a string or a number, got {abridged(val)}; "
                             "the log was edited by hand: restore that line")
    if "run_id" in rec:
        raise StoreError(f"{path}: {where} has a 'run_id' field, which is the run folder's name and no record's; "
                         "the log was edited by hand: remove that field")


def _check_belongs(path: Path, lineno: int, rec: dict, manifest: dict) -> None:
    """A record of another suite or profile than the folder's manifest (pasted in by hand) is refused."""
    for key in ("suite", "suite_version", "profile"):
        if key in manifest and key in rec and rec[key] != manifest[key]:
            raise StoreError(f"{path}: line {lineno} is a record of {key} {rec[key]!r}, but this run folder's "
                             f"manifest says {manifest[key]!r}; the log was edited by hand: move that line out")


def load_runs(paths: Iterable[Path]):
    """Read one or more run folders into one pandas DataFrame (a `run_id` column tells them apart)."""
    import pandas as pd

    frames = []
    for p in paths:
        p = Path(p)
        ep = p / EPISODES
        if not ep.exists():
            raise StoreError(f"{p}: no {EPISODES}; is this a run folder (results/runs/<run_id>)?")
        manifest = read_manifest(p / MANIFEST) if (p / MANIFEST).is_file() else None
        recs = validate_records(ep, read_jsonl_lines(ep), manifest)
        df = pd.json_normalize(recs) if recs else pd.DataFrame(columns=list(REQUIRED_COLUMNS))
        df.insert(0, "run_id", p.name)
        frames.append(df)
    if not frames:
        raise StoreError("no run folders given")
    return pd.concat(frames, ignore_index=True)
