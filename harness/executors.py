"""Executors run evaluation units and yield outcomes as they finish; the parent process alone
writes the results store, so no worker ever touches the log."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from concurrent.futures import as_completed
from dataclasses import dataclass
from typing import Iterator

from harness.core.errors import ConfigError, EpisodeFault, HarnessError, SimulatorUnavailable
from harness.units import EvalUnit

EXECUTORS = ("local", "process", "ray")


@dataclass(frozen=True)
class Outcome:
    unit: EvalUnit
    kind: str  # "ok" | "error" (unit stays pending) | "fatal" (stop the run)
    record: dict | None = None
    error: str | None = None


def _attempt(unit: EvalUnit, state) -> Outcome:
    """Run the unit: its record (a fault in the episode is a failed record, harness/episode.py), or, where
    the harness's own code raised, the error after `unit.retries` more tries (the unit stays pending)."""
    from harness.episode import fault_record, run_unit

    for left in range(unit.retries, -1, -1):
        t0 = time.perf_counter()
        try:
            return Outcome(unit, "ok", record=run_unit(unit, state))
        except SimulatorUnavailable as e:
            return Outcome(unit, "fatal", error=str(e))
        except EpisodeFault as e:  # the wall-clock limit struck outside the episode loop (scoring it)
            return Outcome(unit, "ok", record=fault_record(unit, e, wall_s=time.perf_counter() - t0))
        except Exception:
            error = traceback.format_exc(limit=8)
            if left:
                state.close()  # a fresh simulator and method for the next try
                state.methods.clear()
    return Outcome(unit, "error", error=error)


class LocalExecutor:
    """In process, one unit at a time; simulators stay open across units."""

    def __init__(self) -> None:
        from harness.episode import WorkerState

        self.state = WorkerState()

    def map(self, units: list[EvalUnit]) -> Iterator[Outcome]:
        try:
            for unit in units:
                yield _attempt(unit, self.state)
        finally:
            self.state.close()


_WORKER_STATE = None


def one_thread() -> None:
    """One BLAS/torch thread per worker process: N workers on N cores, not N x N threads. The same for
    Mesa's software rasteriser (lavapipe / llvmpipe renders SAPIEN's and MuJoCo's cameras on CPU), read
    when the driver loads: ManiSkill PickCube demos 14.0 s vs 17.1 s a 4-demo batch, alone on 2 cores.
    torch is set when it is imported, not imported here: a worker running random or the expert in
    robosuite never needs it, and importing it cost each worker about 2 s of CPU and 210 MiB."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("LP_NUM_THREADS", "1")
    after_import("torch", lambda torch: torch.set_num_threads(1))


def after_import(name: str, fn) -> None:
    """`fn(module)` once the top-level module `name` is imported: now if it is, else right after its
    import, whoever imports it (a one-shot finder at the front of sys.meta_path)."""
    import sys

    if name in sys.modules:
        fn(sys.modules[name])
    elif not any(isinstance(f, _AfterImport) and f.name == name for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport(name, fn))


class _AfterImport:
    """A meta-path finder that finds nothing itself: for its module it removes itself, asks the other
    finders, and wraps the loader so `fn` runs on the module once it has executed."""

    def __init__(self, name: str, fn) -> None:
        self.name, self.fn = name, fn

    def find_spec(self, fullname, path=None, target=None):
        import importlib.util
        import sys

        if fullname != self.name:
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run, fn = spec.loader.exec_module, self.fn

        def exec_module(module) -> None:
            run(module)
            fn(module)

        spec.loader.exec_module = exec_module
        return spec


def die_with_parent() -> None:
    """A pool worker ends when the process that started it does (Linux: PR_SET_PDEATHSIG). Why: a run
    stopped with SIGTERM or SIGKILL closes no pool, and its workers went on training and writing
    parts into the cache, beside the next run's. Elsewhere a no-op."""
    import ctypes
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    parent = mp.parent_process()
    if parent is not None and os.getppid() != parent.pid:  # it ended before the call above
        os._exit(1)


def init_worker() -> None:
    global _WORKER_STATE
    die_with_parent()
    one_thread()
    from harness.episode import WorkerState

    _WORKER_STATE = WorkerState()


def worker_state():
    """This worker process's WorkerState (init_worker made it)."""
    return _WORKER_STATE


def run_in_worker(unit: EvalUnit) -> Outcome:
    outcome = _attempt(unit, _WORKER_STATE)
    return Outcome(unit, outcome.kind, record=outcome.record and {**outcome.record, "worker": os.getpid()},
                   error=outcome.error)


class ProcessExecutor:
    """Spawned worker processes, watched by the parent (harness/worker_pool.py): a worker that dies or
    hangs past a unit's limit fails that unit's episode, and a fresh one takes its place."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ConfigError(f"--workers must be at least 1, got {workers}")
        self.workers = workers

    def map(self, units: list[EvalUnit]) -> Iterator[Outcome]:
        from harness.worker_pool import EpisodePool

        with EpisodePool(self.workers) as pool:
            for fut in as_completed([pool.submit(u) for u in units]):
                yield fut.result()


def make_executor(name: str, workers: int, address: str | None = None):
    if name == "local":
        return LocalExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "ray":  # harness/ray_executor.py: Ray is the optional [ray] extra
        from harness.ray_executor import RayExecutor, RayOptions

        return RayExecutor(RayOptions(address, workers))
    import difflib

    near = difflib.get_close_matches(name, EXECUTORS, n=1)
    raise HarnessError(f"unknown executor {name!r}" + (f"; did you mean {near[0]!r}?" if near else "")
                       + f" (executors: {', '.join(EXECUTORS)})")
