"""The runner: suite -> checked plan -> units -> executor -> results store.

Everything that can be wrong with a command (names, profiles, capabilities, regimes, configs) is
checked in `plan()` before any simulator starts. `run()` then skips units already logged in the run
folder, so the same command again resumes and does no duplicate work.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from harness import provenance
from harness.catalog import METHODS, SUITES, TASK_GROUPS, TASKS
from harness.core.errors import ConfigError, IncompatibleError, SimulatorUnavailable
from harness.core.identity import short_hash
from harness.executors import make_executor
from harness.progress import Progress
from harness.store import RunStore
from harness.suite import ResolvedSuite, load_suite, resolve
from harness.training import TrainUnit, is_trained, train_group, train_units
from harness.units import EvalUnit, build_config, expand, task_regimes

DEFAULT_RESULTS = Path("results/runs")


@dataclass(frozen=True)
class RunOptions:
    suite: str  # a registered suite name or a path to a suite YAML
    profile: str | None = None
    executor: str = "local"  # local | process | ray (harness/executors.py, harness/ray_executor.py)
    workers: int = 1  # process: worker processes; ray without `address`: the local instance's CPUs
    address: str | None = None  # ray: the cluster to join ("auto", "ray://head:10001"); None: a local instance
    out: Path | None = None  # the run folder; default results/runs/<run_id>
    results_dir: Path = DEFAULT_RESULTS
    argv: tuple[str, ...] = ()
    quiet: bool = False
    cache_dir: Path = Path("results/cache")  # demos and trained parts, content-addressed (harness/training.py)
    skip_unavailable: bool = False  # drop tasks this machine cannot run (say which) instead of refusing
    extend: bool = False  # grow an existing run folder with an edited suite file's new units (RunStore.open)
    record: bool = False  # write a rerun recording of each unit run (harness/recording.py; `harness view`)
    i3d: str | None = None  # the standard TorchScript I3D, for FVD (else $HARNESS_I3D; neither: FVD missing)


@dataclass
class Plan:
    resolved: ResolvedSuite
    units: list[EvalUnit]
    run_id: str
    run_dir: Path
    trainings: list[TrainUnit] = field(default_factory=list)


@dataclass
class RunSummary:
    run_dir: Path
    total: int
    skipped: int
    ran: int
    errors: list[tuple[str, str]] = field(default_factory=list)
    wall_s: float = 0.0


def suite_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise ConfigError(f"suite file {p} does not exist")
        return p
    return Path(SUITES.get(name))


def expand_task_groups(names: tuple[str, ...]) -> tuple[str, ...]:
    out: list[str] = []
    for n in names:
        for t in TASK_GROUPS.get(n, [n]):
            if t not in out:
                out.append(t)
    return tuple(out)


def plan(opts: RunOptions) -> Plan:
    spec = load_suite(suite_path(opts.suite))
    resolved = resolve(spec, opts.profile)
    resolved = dataclasses.replace(resolved, tasks=expand_task_groups(resolved.tasks))
    missing = {t: TASKS.get(t).unavailable_reason() for t in resolved.tasks}
    missing = {t: why for t, why in missing.items() if why}
    if missing and not opts.skip_unavailable:
        raise IncompatibleError("these tasks cannot run on this machine:\n  - " + "\n  - ".join(
            f"{t}: {why}" for t, why in missing.items()) + "\nrun with --skip-unavailable to go on without them")
    if missing:
        print(f"skipping {len(missing)} task(s) this machine cannot run: {', '.join(missing)}", file=sys.stderr)
        kept = tuple(t for t in resolved.tasks if t not in missing)
        if not kept:
            raise IncompatibleError("no task of the suite can run on this machine")
        resolved = dataclasses.replace(resolved, tasks=kept)
    methods = {m.method: METHODS.get(m.method) for m in resolved.methods}
    for name, mcls in methods.items():
        if mcls.name != name:
            raise ConfigError(f"method {name!r} is registered with a class named {mcls.name!r}; they must match")
    tasks = {}
    for name in resolved.tasks:
        cls = TASKS.get(name)
        if cls.name != name:
            raise ConfigError(f"task {name!r} is registered with a class named {cls.name!r}; they must match")
        tasks[name] = cls
    problems = []
    for entry in resolved.methods:
        mcls = methods[entry.method]
        if spec.capability not in mcls.capabilities:
            problems.append(f"method {entry.method!r} has capabilities {sorted(mcls.capabilities)}; "
                            f"suite {spec.name!r} needs {spec.capability!r}")
            continue
        if mcls.needs_training and not resolved.demos:
            problems.append(f"method {entry.method!r} needs training: give profile {resolved.profile!r} of "
                            f"suite {spec.name!r} a `demos: N` (demos recorded per task from the training seeds)")
        for tname, tcls in tasks.items():
            reason = mcls.unsupported_reason(tcls.info())
            if reason:
                problems.append(f"method {entry.method!r} cannot run {tname!r}: {reason}")
        for why in mcls(build_config(mcls, entry, resolved)).config_problems():
            problems.append(f"method {entry.method!r} (label {entry.label!r}): {why}")
    # Each task runs the suite's regimes it supports (seen tasks: id / ood-env; unseen: ood-task).
    for tname, tcls in tasks.items():
        if not set(resolved.regimes) & set(task_regimes(tcls)):
            problems.append(f"task {tname!r} supports none of the suite's regimes {list(resolved.regimes)} "
                            f"(it supports {list(task_regimes(tcls))})")
    for regime in resolved.regimes:
        if not any(regime in task_regimes(t) for t in tasks.values()):
            problems.append(f"no task of the suite supports regime {regime!r}")
    for tname in resolved.replay_data:
        if tname not in tasks:
            problems.append(f"replay_data names task {tname!r}, which the suite (profile {resolved.profile!r}) "
                            f"does not evaluate; its tasks: {list(tasks)}")
    if problems:
        raise IncompatibleError(f"suite {spec.name!r} (profile {resolved.profile!r}) cannot run:\n  - "
                                + "\n  - ".join(problems))
    from harness.protocol import plan_training

    trains = any(methods[m.method].needs_training for m in resolved.methods)
    training = plan_training(resolved, tasks, trains, expand_task_groups, TASKS, opts.cache_dir)
    from harness.replay import REPLAY, dataset_key, recording_source

    lab = {t: dataset_key(Path(p)) for t, p in resolved.replay_data.items()}
    units = expand(resolved, methods, tasks, training, lab)
    units = [dataclasses.replace(u, replay_source=recording_source(
        opts.cache_dir, u.task, u.task_version, resolved.spec.seeds.test_start, resolved.episodes, resolved.image_size,
        resolved.replay_data.get(u.task))) if u.regime == REPLAY else u for u in units]
    run_id = f"{spec.name}-{resolved.profile}-{short_hash([spec.sha256, resolved.profile], 8)}"
    run_dir = Path(opts.out) if opts.out else Path(opts.results_dir) / run_id
    trainings = train_units(units)
    folder = {(t.config_hash, t.train_key): str(t.folder(run_dir).resolve()) for t in trainings}
    units = [dataclasses.replace(u, checkpoint=folder[(u.config_hash, u.train_key)]) if u.train_seeds else u
             for u in units]
    return Plan(resolved, units, run_id, run_dir, trainings)


def manifest_for(p: Plan, opts: RunOptions) -> dict:
    spec = p.resolved.spec
    return {
        "schema": 1, "run_id": p.run_id, "created": time.time(),
        "suite": spec.name, "suite_version": spec.version, "suite_sha256": spec.sha256,
        "suite_file": str(spec.path), "suite_text": spec.path.read_text(),
        "profile": p.resolved.profile, "capability": spec.capability,
        "seeds": {"train_start": spec.seeds.train_start, "test_start": spec.seeds.test_start,
                  "test": p.resolved.test_seeds()},
        "tasks": list(p.resolved.tasks), "regimes": list(p.resolved.regimes),
        "methods": [{"method": m.method, "label": m.label, "config": m.config} for m in p.resolved.methods],
        "training": _training_provenance(p),
        "units": len(p.units), "unit_ids_hash": short_hash(sorted(u.unit_id for u in p.units)),
        "executor": opts.executor, "workers": opts.workers,
        "provenance": provenance.collect(),
        "command": list(opts.argv or sys.argv),
    }


def _training_provenance(p: Plan) -> dict:
    """The manifest's record of the protocol: each training set with its tasks and its corpus."""
    r = p.resolved
    sets = {t.train_key: t for t in p.trainings}
    return {"train_on": list(r.train_on) if r.train_on else "per-task", "pretrain": r.pretrain,
            "corpus_clips": r.corpus_clips, "post_train_steps": r.post_train_steps,
            "sets": {k: {"tasks": [list(x) for x in t.tasks],
                         "corpus": None if t.train_set is None or t.train_set.corpus is None
                         else {"path": t.train_set.corpus.path, "key": t.train_set.corpus.key}}
                     for k, t in sorted(sets.items())}}


def run(opts: RunOptions) -> RunSummary:
    t0 = time.monotonic()
    p = plan(opts)
    store = RunStore.open(p.run_dir, manifest_for(p, opts),
                          {**provenance.invocation(list(opts.argv) or None), "executor": opts.executor,
                           "workers": opts.workers},
                          extend={u.unit_id for u in p.units} if opts.extend else None)
    try:
        done = store.done_ids()
        todo = [u for u in p.units if u.unit_id not in done]
        if p.resolved.spec.capability == "world_model":
            from harness.gen4d import I3D_DIR
            from harness.metrics4d import i3d_path

            model = i3d_path(opts.i3d)
            if model is not None:
                feats = {"model": str(model.resolve()), "out": str((p.run_dir / I3D_DIR).resolve())}
                todo = [dataclasses.replace(u, i3d=feats) for u in todo]
        if opts.record:
            from harness.recording import recordings_dir

            rec = str(recordings_dir(p.run_dir).resolve())
            todo = [dataclasses.replace(u, record_dir=rec) for u in todo]
        # Group by simulator and task so each worker reuses the environment it built.
        # World-model units: by seed before method, so each recorded episode is rendered once per worker.
        todo.sort(key=lambda u: (u.task, u.regime, u.method, u.label, u.seed) if u.capability == "policy"
                  else (u.task, u.regime, u.seed, u.method, u.label))
        summary = RunSummary(p.run_dir, total=len(p.units), skipped=len(p.units) - len(todo), ran=0)
        log = (lambda *a: None) if opts.quiet else (lambda *a: print(*a, file=sys.stderr))
        log(f"run {p.run_dir}: {len(p.units)} units, {summary.skipped} already logged, {len(todo)} to run")
        progress = Progress(len(todo), f"{p.resolved.spec.name}/{p.resolved.profile}",
                            stream=sys.stderr if not opts.quiet else _Null())
        groups = _training_groups(p, todo)
        if groups and (opts.executor == "ray" or (opts.executor == "process" and opts.workers > 1)):
            # Pipelined: each task's units are evaluated as soon as that task has trained.
            _train_and_evaluate(p, todo, groups, store, summary, progress, log, opts)
        else:
            todo = _train_in_turn(p, todo, groups, store, summary, log, opts)
            for outcome in make_executor(opts.executor, opts.workers, opts.address).map(todo):
                _record(outcome, store, summary, progress, log)
        summary.wall_s = time.monotonic() - t0
        return summary
    finally:
        store.close()


def _record(outcome, store: RunStore, summary: RunSummary, progress: Progress, log) -> None:
    """Log one evaluation outcome: its episode record, or its error (the unit stays pending)."""
    if outcome.kind == "ok":
        store.append({**outcome.record, "finished_at": round(time.time(), 3)})
        summary.ran += 1
        progress.update(outcome.record["success"])
        return
    store.log_error({"unit_id": outcome.unit.unit_id, "kind": outcome.kind, "error": outcome.error})
    if outcome.kind == "fatal":
        raise SimulatorUnavailable(outcome.error)
    summary.errors.append((outcome.unit.unit_id, outcome.error or ""))
    progress.update(None, error=True)
    log(f"unit {outcome.unit.unit_id} ({outcome.unit.method} on {outcome.unit.task}, seed "
        f"{outcome.unit.seed}) raised; it stays pending:\n{outcome.error}")


def _training_groups(p: Plan, todo: list[EvalUnit]) -> list[list[TrainUnit]]:
    """The (config, training set)s that still have units to run and no complete checkpoint, by training
    set (a task, under per-task training). The parts a set's units share (demos, one world model) are
    trained once, whichever unit asks first."""
    pending = {(u.config_hash, u.train_key) for u in todo}
    by_set: dict[str, list[TrainUnit]] = {}
    for t in p.trainings:
        if (t.config_hash, t.train_key) in pending and not is_trained(t, p.run_dir):
            by_set.setdefault(t.train_key, []).append(t)
    return list(by_set.values())


class TrainingQueue:
    """Training jobs handed to workers in turn. A job whose part another worker is building goes to the
    back once, so its worker takes the next job rather than idle on the lock (a task's world model
    trains for 20 min while its other variants queue behind it); the second time round it waits."""

    def __init__(self, jobs: list[list[TrainUnit]]) -> None:
        self.jobs = deque(jobs)
        self.deferred: set[str] = set()

    def __bool__(self) -> bool:
        return bool(self.jobs)

    def pop(self) -> tuple[list[TrainUnit], bool]:
        """The next job and whether its worker should wait for a busy part (it was put back before)."""
        job = self.jobs.popleft()
        return job, any(t.train_id in self.deferred for t in job)

    def put_back(self, job: list[TrainUnit]) -> None:
        self.deferred.update(t.train_id for t in job)
        self.jobs.append(job)


def round_robin(groups: list[list[TrainUnit]]) -> list[list[TrainUnit]]:
    """One-unit jobs, taking each group's next unit in turn: [[a1], [b1], [c1], [a2], [b2], ...]."""
    out, depth = [], max((len(g) for g in groups), default=0)
    for k in range(depth):
        out.extend([g[k]] for g in groups if k < len(g))
    return out


def _report_training(p: Plan, t: TrainUnit, seconds: float, err: str | None, store: RunStore,
                     summary: RunSummary, log) -> bool:
    """A training that raised is logged; its units stay pending (a rerun trains again)."""
    if err is None:
        log(f"trained {t.label} on {t.task} in {seconds:.0f} s -> {t.folder(p.run_dir)}")
        _log_training(store, t.folder(p.run_dir))
        return True
    store.log_error({"train_id": t.train_id, "kind": "train", "method": t.method, "label": t.label,
                     "task": t.task, "error": err})
    summary.errors.append((f"train-{t.train_id}", err))
    log(f"training {t.label} on {t.task} raised; its units stay pending:\n{err}")
    return False


def _log_training(store: RunStore, folder: Path) -> None:
    """The run's record of a training unit (its trained.json), once per unit. Its seconds go with it, so a
    committed run (no checkpoints) keeps what `harness plan` estimates later runs from (harness/cost.py)."""
    import json

    meta = json.loads((folder / "trained.json").read_text())
    keep = ("train_id", "method", "label", "task", "config", "train_seeds", "image_size", "trained_on", "demos_key",
            "corpus", "parts", "demos_s", "fit_s")
    store.log_training({k: meta[k] for k in keep if k in meta})


def _train_in_turn(p: Plan, todo: list[EvalUnit], groups: list[list[TrainUnit]], store: RunStore,
                   summary: RunSummary, log, opts: RunOptions) -> list[EvalUnit]:
    """Train in this process before evaluating; returns the units whose training did not fail."""
    failed = set()
    for t, seconds, err in (r for g in groups for r in train_group(g, p.run_dir, opts.cache_dir, log)):
        if not _report_training(p, t, seconds, err, store, summary, log):
            failed.add((t.config_hash, t.train_key))
    return [u for u in todo if (u.config_hash, u.train_key) not in failed]


@contextmanager
def _pools(p: Plan, opts: RunOptions):
    """Where training jobs and evaluation units go: (submit_train(job, wait_for_parts) -> Future,
    submit_eval(unit) -> Future of its Outcome, how many training jobs to have running at once)."""
    if opts.executor == "ray":
        from harness.ray_executor import RayCluster, RayOptions

        with RayCluster(RayOptions(opts.address, opts.workers)) as cluster:
            yield ((lambda job, wait: cluster.submit_train(job, p.run_dir, opts.cache_dir, wait)), cluster.submit,
                   cluster.cpus())
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from harness.executors import die_with_parent
    from harness.training import train_group_in_worker
    from harness.worker_pool import EpisodePool

    with ProcessPoolExecutor(opts.workers, mp_context=mp.get_context("spawn"), initializer=die_with_parent) as tpool, \
            EpisodePool(opts.workers) as epool:
        yield ((lambda job, wait: tpool.submit(train_group_in_worker, job, p.run_dir, opts.cache_dir, wait)),
               epool.submit, opts.workers)


def _train_and_evaluate(p: Plan, todo: list[EvalUnit], groups: list[list[TrainUnit]], store: RunStore,
                        summary: RunSummary, progress: Progress, log, opts: RunOptions) -> None:
    """Training jobs in one pool of workers, evaluation units in another (the process executor), or both as
    Ray tasks; a unit's episodes are sent as soon as it has trained. Training units are handed out one at a
    time, round robin over tasks: a task's units share parts (demos, one world model), so neighbours in
    the queue are of different tasks and rarely wait on each other's part (`atomic_dir` locks it;
    a job that meets one busy goes to the back of the queue once, TrainingQueue); one group per task
    would leave the last task's units training in turn on one core."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from harness.training import PartBusy

    training = {(t.config_hash, t.train_key) for g in groups for t in g}
    queue = TrainingQueue(round_robin(groups))
    with _pools(p, opts) as (submit_train, submit_eval, slots):
        n_train = min(slots, len(queue.jobs))
        log(f"training {len(training)} units of {len(groups)} training sets, {n_train} at a time ({opts.executor}); "
            "each unit's episodes are evaluated as soon as it has trained")
        futures: dict = {}

        def evaluate(units: list[EvalUnit]) -> None:
            for u in units:
                futures[submit_eval(u)] = ("eval", u)

        def train_next() -> None:
            # One job per training slot at a time, so a job put back goes behind the ones not yet run.
            if queue:
                job, wait_for_parts = queue.pop()
                futures[submit_train(job, wait_for_parts)] = ("train", job)

        for _ in range(n_train):
            train_next()
        evaluate([u for u in todo if (u.config_hash, u.train_key) not in training])
        try:
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done:
                    kind, item = futures.pop(fut)
                    if kind == "train":
                        try:
                            results = fut.result()
                        except Exception as e:  # the worker died (killed, out of memory)
                            results = [(t, 0.0, f"training worker failed: {e!r}") for t in item]
                        busy, ok = [], set()
                        for t, s, err in results:
                            if isinstance(err, PartBusy):
                                busy.append(t)
                                log(f"{t.label} on {t.task} needs a part in the making ({err}); it goes to the "
                                    "back of the training queue")
                            elif _report_training(p, t, s, err, store, summary, log):
                                ok.add((t.config_hash, t.train_key))
                        if busy:
                            queue.put_back(busy)
                        evaluate([u for u in todo if (u.config_hash, u.train_key) in ok])
                        train_next()
                        continue
                    _record(fut.result(), store, summary, progress, log)
        finally:
            for fut in futures:
                fut.cancel()


class _Null:
    def write(self, *_):
        pass

    def flush(self):
        pass

    def isatty(self):
        return False

