"""Training units: a method that learns (`needs_training`) is fitted once per (config, task) on demos
recorded from the suite's training seeds, before its evaluation units run.

    CACHE/demos/<task>-<hash>/                  LeRobot v3 demos, keyed by what makes them
    CACHE/components/<kind>-<hash>/             trained parts (harness/parts.py), handed to `fit`
                                                as the request's PartsCache
    RUN/artifacts/train-<train_id>/trained.json  the checkpoint; trained.json is written last
CACHE is results/cache by default (`harness run --cache-dir`); deleting it costs only time.

Every folder is named by a hash of its content's identity and is written under a temporary name,
then renamed, so an interrupted run resumes without reusing anything half-written, and nothing
depends on which worker made it.
"""

from __future__ import annotations

import json
import shutil
import time
import traceback
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from harness.core.api import TrainRequest
from harness.core.identity import short_hash
from harness.parts import CACHE_VERSION, FolderPartsCache, PartBusy, atomic_dir, parts_busy_raise
from harness.units import EvalUnit


@dataclass(frozen=True)
class TrainUnit:
    train_id: str
    method: str
    label: str
    config: dict
    config_hash: str
    task: str
    task_version: int
    image_size: tuple[int, int]
    train_seeds: tuple[int, int]  # (first, count)
    method_version: int = 1
    identity: dict = field(default_factory=dict)  # Method.identity(): what the config's fields do not say

    def folder(self, run_dir: Path) -> Path:
        return Path(run_dir) / "artifacts" / f"train-{self.train_id}"


def train_units(units: list[EvalUnit]) -> list[TrainUnit]:
    """One training unit per (method config, task) among the evaluation units that need one."""
    out: dict[str, TrainUnit] = {}
    for u in units:
        if u.train_seeds is None:
            continue
        ident = {"method": u.method, "config": u.config, "task": u.task, "task_version": u.task_version,
                 "image_size": list(u.image_size), "train_seeds": list(u.train_seeds),
                 "method_version": u.method_version, **({"identity": u.identity} if u.identity else {})}
        tid = short_hash(ident, 20)
        out.setdefault(tid, TrainUnit(tid, u.method, u.label, u.config, u.config_hash, u.task, u.task_version,
                                      tuple(u.image_size), tuple(u.train_seeds), u.method_version, u.identity))
    return list(out.values())


def demos_folder(cache_dir: Path, task: str, task_version: int, seeds: tuple[int, int],
                 image_size: tuple[int, int]) -> Path:
    key = short_hash({"task": task, "version": task_version, "seeds": list(seeds), "image_size": list(image_size),
                      "cache": CACHE_VERSION}, 12)
    return Path(cache_dir) / "demos" / f"{task.replace('/', '-')}-{key}"


def ensure_demos(cache_dir: Path, task: str, task_version: int, seeds: tuple[int, int], image_size: tuple[int, int],
                 log: Callable[[str], None]) -> Path:
    from harness.catalog import TASKS
    from tasks.demos import DemoConfig, record_demos

    final = demos_folder(cache_dir, task, task_version, seeds, image_size)

    def build(tmp: Path) -> None:
        shutil.rmtree(tmp)  # record_demos creates its own folder
        stats = record_demos(DemoConfig(task=task, n=seeds[1], seed_start=seeds[0], image_size=tuple(image_size)),
                             TASKS.get(task), tmp, progress=log)
        log(f"[demos {task}] {stats['episodes']} demos, {stats['failures']} expert failures, "
            f"{stats['wall_s']:.0f} s")

    return atomic_dir(final, build)


def parts_cache(cache_dir: Path) -> FolderPartsCache:
    """The parts cache of a run's cache folder (what `fit` builds its parts in)."""
    return FolderPartsCache(Path(cache_dir) / "components")


def is_trained(unit: TrainUnit, run_dir: Path) -> bool:
    return (unit.folder(run_dir) / "trained.json").is_file()


def train(unit: TrainUnit, run_dir: Path, cache_dir: Path, log: Callable[[str], None] = print) -> Path:
    """Fit the method for one (config, task), unless its checkpoint is already complete."""
    from harness.catalog import METHODS
    from tasks.demos import RecordedDemos

    folder = unit.folder(run_dir)
    if is_trained(unit, run_dir):
        return folder
    t0 = time.perf_counter()
    demos = ensure_demos(cache_dir, unit.task, unit.task_version, unit.train_seeds, unit.image_size, log)
    t_demos = time.perf_counter() - t0
    cls = METHODS.get(unit.method)
    method = cls(cls.Config(**unit.config))

    def build(tmp: Path) -> None:
        timings = method.fit(TrainRequest(task=unit.task, demos=RecordedDemos(demos), parts=parts_cache(cache_dir),
                                          out=tmp, image_size=unit.image_size, seed=unit.train_seeds[0],
                                          log=log)) or {}
        (tmp / "trained.json").write_text(json.dumps({
            "train_id": unit.train_id, "method": unit.method, "label": unit.label, "task": unit.task,
            "config": unit.config, "train_seeds": list(unit.train_seeds), "image_size": list(unit.image_size),
            "demos": str(demos),
            "demos_s": round(t_demos, 2), "fit_s": round(time.perf_counter() - t0 - t_demos, 2),
            "timings": timings, "finished_at": round(time.time(), 3)}, indent=2, default=str))

    if folder.exists() and not is_trained(unit, run_dir):
        shutil.rmtree(folder)
    return atomic_dir(folder, build)


def train_group(units: list[TrainUnit], run_dir: Path, cache_dir: Path,
                log: Callable[[str], None] = print) -> Iterator[tuple[TrainUnit, float, str | PartBusy | None]]:
    """Train units in turn; yields (unit, seconds, traceback or None) as each ends, never raises.
    Under `parts_busy_raise`, a unit that needs a part being built elsewhere yields its PartBusy: the
    parts it had finished stay cached, so trying it again later loses nothing."""
    for unit in units:
        t0 = time.monotonic()
        try:
            train(unit, run_dir, cache_dir, log)
            yield unit, time.monotonic() - t0, None
        except PartBusy as busy:
            yield unit, time.monotonic() - t0, busy
        except Exception:
            yield unit, time.monotonic() - t0, traceback.format_exc()


def train_group_in_worker(units: list[TrainUnit], run_dir: Path, cache_dir: Path, wait_for_parts: bool = True) -> list:
    """`train_group` in a spawned worker process, whose log goes to its stderr."""
    import sys

    from harness.executors import one_thread

    one_thread()

    def log(*a) -> None:
        print(*a, file=sys.stderr, flush=True)

    with nullcontext() if wait_for_parts else parts_busy_raise():
        return list(train_group(units, run_dir, cache_dir, log))
