"""Issue 34: the parts cache (harness/parts.py) against faults. A training worker SIGKILLed while it
builds a part leaves nothing a later run reuses, and its lock does not outlive it: the next build takes
the lock over and builds the part again, from scratch. The part is a real one, the cheapest the harness
builds: a ci task's training demos (one expert episode of ManiSkill PushCube at 32 x 32, recorded by
`harness.training.ensure_demos`, the call a training worker makes first), killed once the folder under
construction holds files.

A part changed on disk after it was built is rebuilt, not loaded: tests/test_store_security_faults.py's
test_a_cached_part_changed_on_disk_is_detected_and_not_loaded. Here, the converse: what a part's user
writes into it by design (PointAction's rollout cache) is no such change."""

from __future__ import annotations

import fcntl
import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from harness.parts import CHECKSUMS, changed_files, lock_file, parts_busy_raise
from harness.training import demos_folder, ensure_demos

ROOT = Path(__file__).resolve().parent.parent
TASK, SEEDS, SIZE = "maniskill/PushCube", (0, 1), (32, 32)
pytestmark = pytest.mark.timeout(300)


def _task_version() -> int:
    from harness.catalog import TASKS

    return TASKS.get(TASK).version


def _builder(cache: Path) -> subprocess.Popen:
    """A process recording the demos, as a training worker does."""
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from harness.training import ensure_demos
        ensure_demos({str(cache)!r}, {TASK!r}, {_task_version()}, {SEEDS!r}, {SIZE!r},
                     lambda m: print(m, flush=True))
        print("finished", flush=True)
    """)
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)


def _lock_is_free(lock: Path) -> bool:
    with open(lock, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        fcntl.flock(f, fcntl.LOCK_UN)
        return True


def test_a_worker_killed_mid_build_leaves_no_part_and_the_next_build_takes_over_and_rebuilds(tmp_path):
    cache = tmp_path / "cache"
    final = demos_folder(cache, TASK, _task_version(), SEEDS, SIZE)
    partial, lock = final.with_name(final.name + ".partial"), lock_file(final)
    proc = _builder(cache)
    try:
        deadline = time.monotonic() + 180
        # Mid-build: the recorder has opened its files in the folder being built, and not finished.
        while proc.poll() is None and time.monotonic() < deadline and not (
                partial.is_dir() and any(p.is_file() for p in partial.rglob("*"))):
            time.sleep(0.05)
        assert proc.poll() is None, f"the build ended before it could be killed (exit {proc.returncode})"
        assert partial.is_dir(), "the build did not start within 180 s"
        assert not _lock_is_free(lock), "the builder does not hold the part's lock while it builds"
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
        seen = proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert "finished" not in seen and " demos, " not in seen, seen  # ensure_demos' line once all are recorded

    # What the dead worker left: a half-built folder under its temporary name, and its lock file;
    # no part under the key's name, so nothing for a later run to find and load.
    assert not final.exists(), f"{final}: a part under its final name after its builder was killed mid-build"
    assert partial.is_dir() and any(p.is_file() for p in partial.rglob("*")), "the kill struck before any file"
    assert lock.exists() and _lock_is_free(lock), "the dead worker's lock is still held"

    # The next build (under parts_busy_raise: were the lock still held, PartBusy at once instead of a hang)
    # takes the lock over, throws the half away and records the demos again.
    log: list[str] = []
    with parts_busy_raise():
        got = ensure_demos(cache, TASK, _task_version(), SEEDS, SIZE, log.append)
    assert got == final and final.is_dir()
    # ensure_demos logs its "[demos T] N demos, ..." line only from the build it runs: the part was rebuilt
    assert any(f"{SEEDS[1]} demos, " in m for m in log), f"the part was not rebuilt: {log}"
    info = json.loads((final / "meta" / "info.json").read_text())
    assert info["total_episodes"] == SEEDS[1]
    assert (final / CHECKSUMS).is_file() and changed_files(final) == []  # sealed as built
    assert sorted(p.name for p in final.parent.iterdir()) == [final.name], "a half or a lock was left behind"

    # And a later run reuses it as it is (no build).
    again: list[str] = []
    assert ensure_demos(cache, TASK, _task_version(), SEEDS, SIZE, again.append) == final and again == []


def test_a_cache_the_part_user_keeps_inside_it_is_no_change_but_any_other_added_file_is(tmp_path):
    """PointAction caches its generated rollouts in its world model's folder (`rollouts/`, written while it
    evaluates). Sealed with the part, the first evaluation made the world model "changed on disk": every
    later run moved it aside and trained it again (found by tests/test_fault_run.py)."""
    from harness.parts import FolderPartsCache

    builds = []

    def build(folder: Path) -> None:
        builds.append(folder)
        (folder / "world.safetensors").write_bytes(b"weights")

    cache = FolderPartsCache(tmp_path / "components")
    part = cache.get_or_build("world", {"d": 1}, build)
    (part / "rollouts").mkdir()
    (part / "rollouts" / "0123.npz").write_bytes(b"a rollout")
    (part / "rollouts" / "4567.99.tmp.npz").write_bytes(b"another worker's, being written")
    assert changed_files(part) == [] and cache.get_or_build("world", {"d": 1}, build) == part and len(builds) == 1
    (part / "extra.safetensors").write_bytes(b"not built here")  # anything else added is a change
    assert changed_files(part) == ["extra.safetensors"]
    again = cache.get_or_build("world", {"d": 1}, build)
    assert len(builds) == 2 and sorted(p.name for p in again.iterdir()) == [CHECKSUMS, "world.safetensors"]
