"""The parts cache: content-addressed folders of trained parts (and recorded demos) that configs,
variants, workers and runs share, each built once.

    CACHE/components/<kind>-<hash>/   a part, named by a hash of what makes it (its kind and key)

A folder is built under a temporary name and renamed into place, so an interrupted build leaves
nothing reusable and nothing depends on which worker made it. Parallel workers that need the same
part at once take an exclusive lock beside it: the second waits and reuses the first one's folder.
"""

from __future__ import annotations

import shutil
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


def atomic_dir(final: Path, build: Callable[[Path], None]) -> Path:
    """Build a folder under a temporary name and rename it into place (a crash leaves no half).
    Parallel training workers may need the same part at once: an exclusive lock beside the folder
    makes the second wait for the first and reuse its folder, rather than build it again (or delete
    the first one's half-built copy); under `parts_busy_raise` the second raises PartBusy instead."""
    final = Path(final)
    if final.exists():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    lock = lock_file(final)
    with _exclusive(lock, busy=None if _WAIT_FOR_PARTS.get() else final):
        if final.exists():  # built by another process while this one waited
            return final
        tmp = final.with_name(final.name + ".partial")
        if tmp.exists():
            shutil.rmtree(tmp)  # left by an interrupted run: start it again
        tmp.mkdir(parents=True)
        build(tmp)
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
