"""Executors run evaluation units and yield outcomes as they finish; the parent process alone
writes the results store, so no worker ever touches the log."""

from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Iterator

from harness.core.errors import ConfigError, HarnessError, SimulatorUnavailable
from harness.units import EvalUnit

EXECUTORS = ("local", "process")


@dataclass(frozen=True)
class Outcome:
    unit: EvalUnit
    kind: str  # "ok" | "error" (unit stays pending) | "fatal" (stop the run)
    record: dict | None = None
    error: str | None = None


def _attempt(unit: EvalUnit, state) -> Outcome:
    from harness.episode import run_unit

    try:
        return Outcome(unit, "ok", record=run_unit(unit, state))
    except SimulatorUnavailable as e:
        return Outcome(unit, "fatal", error=str(e))
    except Exception:
        return Outcome(unit, "error", error=traceback.format_exc(limit=8))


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
    when the driver loads: ManiSkill PickCube demos 14.0 s vs 17.1 s a 4-demo batch, alone on 2 cores."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("LP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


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


def run_in_worker(unit: EvalUnit) -> Outcome:
    outcome = _attempt(unit, _WORKER_STATE)
    return Outcome(unit, outcome.kind, record=outcome.record and {**outcome.record, "worker": os.getpid()},
                   error=outcome.error)


class ProcessExecutor:
    """A pool of spawned worker processes (spawn: EGL/Vulkan contexts do not survive fork)."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ConfigError(f"--workers must be at least 1, got {workers}")
        self.workers = workers

    def map(self, units: list[EvalUnit]) -> Iterator[Outcome]:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=init_worker) as pool:
            pending = {pool.submit(run_in_worker, u): u for u in units}
            try:
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        unit = pending.pop(fut)
                        try:
                            yield fut.result()
                        except Exception as e:  # the worker died (e.g. killed, out of memory)
                            yield Outcome(unit, "error", error=f"worker failed: {e!r}")
            finally:
                for fut in pending:
                    fut.cancel()


def make_executor(name: str, workers: int):
    if name == "local":
        return LocalExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    import difflib

    near = difflib.get_close_matches(name, EXECUTORS, n=1)
    raise HarnessError(f"unknown executor {name!r}" + (f"; did you mean {near[0]!r}?" if near else "")
                       + f" (executors: {', '.join(EXECUTORS)})")
