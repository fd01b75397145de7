"""Training units: a method that learns (`needs_training`) is fitted once per (config, training set) on
demos recorded from the suite's training seeds, before its evaluation units run. The training set is
the suite's scope (harness/protocol.py): each task's own demos (per-task), or one set of tasks whose
demos are pooled (a multi-task fit, evaluated on every task of the suite, unseen ones included), with
the suite's pretraining corpus beside it.

    CACHE/demos/<task>-<hash>/                  LeRobot v3 demos, keyed by what makes them
    CACHE/corpus/<task>-<hash>/                 pretraining-corpus clips (harness/corpus.py)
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

from harness.core.api import PAPER_FRAMES, STEPS_PER_CHUNK_STEP, DemoSet, TrainRequest
from harness.core.errors import HarnessError
from harness.core.identity import short_hash
from harness.parts import CACHE_VERSION, FolderPartsCache, PartBusy, atomic_dir, parts_busy_raise
from harness.protocol import TrainingSet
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
    train_set: TrainingSet | None = None  # None: per-task on `task` (units made before scopes existed)

    def folder(self, run_dir: Path) -> Path:
        return Path(run_dir) / "artifacts" / f"train-{self.train_id}"

    @property
    def train_key(self) -> str:
        return self.train_set.key if self.train_set is not None else self.task

    @property
    def tasks(self) -> tuple[tuple[str, int], ...]:
        """(task, version) of every task whose demos it fits on."""
        return self.train_set.tasks if self.train_set is not None else ((self.task, self.task_version),)


def train_units(units: list[EvalUnit]) -> list[TrainUnit]:
    """One training unit per (method config, training set) among the evaluation units that need one."""
    out: dict[str, TrainUnit] = {}
    for u in units:
        if u.train_seeds is None:
            continue
        tset = u.train_set
        shared = tset is not None and tset.identity() is not None
        # Per-task without a corpus: the id as it was before scopes, so committed runs keep their ids.
        where = ({"training": tset.identity()} if shared else {"task": u.task, "task_version": u.task_version})
        if shared and tset.per_task:  # per-task with a corpus: one training unit per task, not one for all
            where.update(task=u.task, task_version=u.task_version)
        ident = {"method": u.method, "config": u.config, **where,
                 "image_size": list(u.image_size), "train_seeds": list(u.train_seeds),
                 "method_version": u.method_version, **({"identity": u.identity} if u.identity else {})}
        tid = short_hash(ident, 20)
        name = tset.name if tset is not None else u.task
        version = u.task_version if tset is None or tset.per_task else 0
        out.setdefault(tid, TrainUnit(tid, u.method, u.label, u.config, u.config_hash, name, version,
                                      tuple(u.image_size), tuple(u.train_seeds), u.method_version, u.identity, tset))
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


class MultiTaskDemos(DemoSet):
    """The demos of several tasks as one training set: each chunk carries its task and instruction."""

    def __init__(self, name: str, members: dict[str, DemoSet]) -> None:
        if not members:
            raise ValueError(f"training set {name!r} has no task")
        self.name, self.members = name, dict(members)

    @property
    def key(self) -> str:
        return f"set-{short_hash({t: d.key for t, d in self.members.items()}, 12)}"

    @property
    def path(self) -> Path:
        return Path(next(iter(self.members.values())).path).parent

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(self.members)

    @property
    def instruction(self) -> str:
        said = {d.instruction for d in self.members.values()}
        if len(said) > 1:
            raise ValueError(f"training set {self.name!r} has {len(said)} instructions: read each chunk's")
        return said.pop()

    def chunks(self, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> list[dict]:
        out = []
        for task, demos in self.members.items():
            instruction = demos.instruction
            out.extend({**c, "task": task, "instruction": instruction} for c in demos.chunks(frames, stride))
        return out


def training_demos(unit: TrainUnit, cache_dir: Path, log: Callable[[str], None]) -> DemoSet:
    """The unit's training set, its demos recorded first where the cache lacks them. One task under
    per-task training is that task's demo folder itself (so its parts keep their keys)."""
    from tasks.demos import RecordedDemos

    folders = {t: ensure_demos(cache_dir, t, v, unit.train_seeds, unit.image_size, log) for t, v in unit.tasks}
    if unit.train_set is None or unit.train_set.per_task:
        return RecordedDemos(next(iter(folders.values())))
    return MultiTaskDemos(unit.task, {t: RecordedDemos(f) for t, f in folders.items()})


def training_corpus(unit: TrainUnit, cache_dir: Path, log: Callable[[str], None]):
    """The unit's pretraining corpus (a VideoCorpus recorded on first need), or None."""
    ref = unit.train_set.corpus if unit.train_set is not None else None
    if ref is None:
        return None
    from harness.corpus import RecordedCorpus, load_corpus

    corpus = RecordedCorpus(load_corpus(Path(ref.path)), cache_dir, unit.image_size, ref.clips, log)
    if corpus.key != ref.key:
        raise HarnessError(f"corpus {ref.path} changed since the run was planned (key {ref.key} -> {corpus.key}); "
                           "run the command again to plan with it")
    return corpus


def train(unit: TrainUnit, run_dir: Path, cache_dir: Path, log: Callable[[str], None] = print) -> Path:
    """Fit the method for one (config, training set), unless its checkpoint is already complete."""
    from harness.catalog import METHODS

    folder = unit.folder(run_dir)
    if is_trained(unit, run_dir):
        return folder
    t0 = time.perf_counter()
    demos = training_demos(unit, cache_dir, log)
    corpus = training_corpus(unit, cache_dir, log)
    t_demos = time.perf_counter() - t0
    cls = METHODS.get(unit.method)
    method = cls(cls.Config(**unit.config))

    parts = parts_cache(cache_dir)

    def build(tmp: Path) -> None:
        timings = method.fit(TrainRequest(task=unit.task, demos=demos, parts=parts,
                                          out=tmp, image_size=unit.image_size, seed=unit.train_seeds[0],
                                          log=log, pretrain=corpus)) or {}
        (tmp / "trained.json").write_text(json.dumps({
            "train_id": unit.train_id, "method": unit.method, "label": unit.label, "task": unit.task,
            "config": unit.config, "train_seeds": list(unit.train_seeds), "image_size": list(unit.image_size),
            # What reached the fit (tests/test_protocol.py checks no unseen task is among them).
            "trained_on": [t for t, _ in unit.tasks], "demos": str(demos.path), "demos_key": demos.key,
            "corpus": None if corpus is None else {"name": corpus.name, "key": corpus.key,
                                                   "sources": [s.label for s in corpus.spec.sources]},
            "parts": list(dict.fromkeys(parts.used)),  # the cached parts it used, by name (key)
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
