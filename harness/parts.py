"""The parts cache: content-addressed folders of trained parts (and recorded demos) that configs,
variants, workers and runs share, each built once.

    CACHE/components/<kind>-<hash>/   a part, named by a hash of what makes it (its kind and key)

A folder is built under a temporary name and renamed into place, so an interrupted build leaves
nothing reusable and nothing depends on which worker made it. It holds the SHA-256 of each of its files
(CHECKSUMS), checked whenever the folder is handed out: a part changed on disk after it was built is
moved aside and built again, never loaded (a cache its user keeps inside it, UNSEALED, is not sealed).
Parallel workers that need the same part at once take an exclusive lock beside it: the second waits
and reuses the first one's folder.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any, Callable, Mapping

from harness.core.api import PartsCache
from harness.core.identity import short_hash


# Bump when a change to how demos or parts are made makes cached ones stale.
CACHE_VERSION = 2  # 2: expert runs settle SETTLE_STEPS past their first success


class PartBusy(RuntimeError):
    """A part another process is building, met where waiting for it was switched off (`parts_busy_raise`)."""


# Whether atomic_dir waits for a part another process holds. A training worker with other jobs queued
# is better off putting the unit back and taking the next one: a task's world model trains for 20 min.
_WAIT_FOR_PARTS: ContextVar[bool] = ContextVar("wait_for_parts", default=True)


@contextmanager
def parts_busy_raise():
    """Within the block, atomic_dir raises PartBusy rather than wait for a part being built elsewhere."""
    token = _WAIT_FOR_PARTS.set(False)
    try:
        yield
    finally:
        _WAIT_FOR_PARTS.reset(token)


CHECKSUMS = ".sha256.json"  # in each part's folder: {relative path: sha256} of every other file
# Subfolders a part's user writes into after the build, outside its checksums: PointAction's cache of
# generated rollouts in its world model's folder (methods/pointaction/method.py, `rollout_cache`), keyed
# by what generated them. Sealed, the first evaluation's rollouts made the part "changed on disk", and
# every later run moved the trained world model aside and trained it again.
UNSEALED = ("rollouts",)


def _sealed(rel: Path) -> bool:
    return rel.name != CHECKSUMS and not (len(rel.parts) > 1 and rel.parts[0] in UNSEALED)


def _digests(folder: Path) -> dict[str, str]:
    out = {}
    for f in sorted(p for p in folder.rglob("*") if p.is_file() and _sealed(p.relative_to(folder))):
        h = hashlib.sha256()
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        out[f.relative_to(folder).as_posix()] = h.hexdigest()
    return out


def _seal(folder: Path) -> None:
    (folder / CHECKSUMS).write_text(json.dumps(_digests(folder), indent=1, sort_keys=True) + "\n")


def changed_files(folder: Path) -> list[str]:
    """The files of a built part that differ from its checksums (added, removed or edited); [] when intact.
    A folder built before checksums existed is sealed as it is now (trusted on first use)."""
    sums = folder / CHECKSUMS
    if not sums.is_file():
        _seal(folder)
        return []
    try:
        want = json.loads(sums.read_text())
    except ValueError:
        return [CHECKSUMS]
    if not isinstance(want, dict):
        return [CHECKSUMS]
    want = {k: v for k, v in want.items() if _sealed(Path(k))}  # sums sealed before UNSEALED existed
    got = _digests(folder)
    return sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))


def _intact(final: Path) -> bool:
    """Whether the built part at `final` is as it was built; if not it is moved aside (kept, to look at)."""
    changed = changed_files(final)
    if not changed:
        return True
    aside = final.with_name(f"{final.name}.changed-{int(time.time())}")
    try:
        final.rename(aside)
    except FileNotFoundError:  # another process moved it aside first
        return False
    print(f"[parts] {final}: {', '.join(changed[:3])}{' ...' if len(changed) > 3 else ''} changed on disk after "
          f"the part was built (SHA-256); moved to {aside.name}, building it again", file=sys.stderr)
    return False


def atomic_dir(final: Path, build: Callable[[Path], None]) -> Path:
    """Build a folder under a temporary name and rename it into place (a crash leaves no half).
    Parallel training workers may need the same part at once: an exclusive lock beside the folder
    makes the second wait for the first and reuse its folder, rather than build it again (or delete
    the first one's half-built copy); under `parts_busy_raise` the second raises PartBusy instead."""
    final = Path(final)
    if final.exists() and _intact(final):
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    lock = lock_file(final)
    with _exclusive(lock, busy=None if _WAIT_FOR_PARTS.get() else final):
        if final.exists():  # built by another process while this one waited (and sealed by it)
            return final
        tmp = final.with_name(final.name + ".partial")
        if tmp.exists():
            shutil.rmtree(tmp)  # left by an interrupted run: start it again
        tmp.mkdir(parents=True)
        build(tmp)
        _seal(tmp)
        tmp.rename(final)
        # Safe while still held: anyone who opens the lock from now on finds `final` once they hold it.
        lock.unlink(missing_ok=True)
    return final


def lock_file(final: Path) -> Path:
    """The lock beside a part's folder that whoever builds it holds."""
    return final.with_name(f".{final.name}.lock")


@contextmanager
def _exclusive(lock_file: Path, busy: Path | None = None):
    """An advisory lock (flock) held while the block runs; released when the process dies, too.
    With `busy` (the part it guards), a lock held elsewhere raises PartBusy rather than waits."""
    import fcntl

    with open(lock_file, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (fcntl.LOCK_NB if busy else 0))
        except BlockingIOError:
            raise PartBusy(f"{busy} is being built by another process") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)




class FolderPartsCache(PartsCache):
    """The PartsCache a TrainRequest carries: parts under one folder (results/cache/components)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.used: list[str] = []  # the folders handed out, by name: a training unit's provenance

    def folder(self, kind: str, key: Mapping[str, Any]) -> Path:
        if not kind or "/" in kind:
            raise ValueError(f"part kind {kind!r}: a non-empty name without '/'")
        return self.root / f"{kind}-{short_hash({'kind': kind, 'key': dict(key), 'cache': CACHE_VERSION}, 12)}"

    def get_or_build(self, kind: str, key: Mapping[str, Any], build: Callable[[Path], None]) -> Path:
        folder = atomic_dir(self.folder(kind, key), build).resolve()
        self.used.append(folder.name)
        return folder
