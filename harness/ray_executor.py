"""The `ray` executor: evaluation and training units as Ray tasks, each asking for the resources its
method declares (`Method.resources`: CPUs, and GPUs when the run's device is one). The driver (the
`harness run` process) stays the one writer of the results store: a task returns its unit's Outcome, and
the runner logs it as it arrives, so an interrupted run resumes exactly as with the other executors
(units already logged are never sent again).

Parts are shared through the run's cache folder and run folder, given to tasks as absolute paths: on a
cluster both must be on a filesystem every node mounts at the same path (NFS, a cluster volume), and the
project installed on every node (`pip install 'pointaction-bench[ray]'`). Without `--address` a local
Ray instance is started with `--workers` CPUs and shut down at the end; `--address auto` joins the
running cluster (`ray start --head` / a KubeRay cluster) and leaves it running.

Each Ray worker process keeps one WorkerState (simulators and loaded methods stay open across the units
it runs, as in the process executor). A Ray worker that dies mid-unit fails that unit's episode with
`worker_died`, as in harness/worker_pool.py."""

from __future__ import annotations

import os
from concurrent.futures import Future, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from harness.core.errors import ConfigError, EpisodeFault
from harness.units import EvalUnit

INSTALL_HINT = "pip install 'pointaction-bench[ray]' (or: pip install 'ray>=2.40,<3')"

_STATE = None  # this Ray worker process's WorkerState


def _ray():
    # RAY_AUTH_MODE is left as the user set it: Ray reads it when imported, and a local instance started
    # after a change of it refuses its own driver ("Token authentication is enabled on this client...").
    try:
        import ray
    except ImportError as e:
        raise ConfigError(f"--executor ray needs Ray, which is not installed here ({e}); {INSTALL_HINT}") from None
    return ray


def in_ray_worker() -> bool:
    """Whether this process is a Ray worker running the harness's units."""
    return _STATE is not None


def on_gpu() -> bool:
    """Whether this run's units use a GPU (POINTACTION_DEVICE names one): only then do they ask Ray for GPUs."""
    return os.environ.get("POINTACTION_DEVICE", "cpu").strip().lower() not in ("", "cpu")


def unit_resources(method: str, training: bool, gpu: bool) -> dict:
    """Ray's `num_cpus` / `num_gpus` for one unit of `method`."""
    from harness.catalog import METHODS

    r = METHODS.get(method).resources
    cpus, gpus = (r.train_cpus, r.train_gpus) if training else (r.cpus, r.gpus)
    return {"num_cpus": cpus, "num_gpus": gpus if gpu else 0}


def _threads(cpus: float) -> None:
    """As many torch / BLAS / Mesa threads as the CPUs Ray gave the task (Ray sets OMP_NUM_THREADS itself)."""
    n = str(max(1, int(cpus)))
    os.environ["OMP_NUM_THREADS"] = n
    os.environ.setdefault("LP_NUM_THREADS", n)
    try:
        import torch

        torch.set_num_threads(int(n))
    except ImportError:
        pass


def _evaluate(unit: EvalUnit, cpus: float):
    """A Ray task: one evaluation unit in this worker's WorkerState."""
    global _STATE
    from harness.executors import _attempt

    if _STATE is None:
        _threads(cpus)
        from harness.episode import WorkerState

        _STATE = WorkerState()
    outcome = _attempt(unit, _STATE)
    if outcome.record is not None:
        outcome = type(outcome)(unit, outcome.kind, record={**outcome.record, "worker": f"ray:{os.getpid()}"},
                                error=outcome.error)
    return outcome


def _train(job: list, run_dir: Path, cache_dir: Path, wait_for_parts: bool, cpus: float) -> list:
    """A Ray task: one training job (harness/training.py train_group_in_worker)."""
    from harness.training import train_group_in_worker

    _threads(cpus)
    return train_group_in_worker(job, run_dir, cache_dir, wait_for_parts)


@dataclass(frozen=True)
class RayOptions:
    address: str | None = None  # None: a local instance of `num_cpus` CPUs; "auto" or ray://...: a cluster
    num_cpus: int = 2  # the local instance's CPUs (`--workers`); ignored when joining a cluster


class RayCluster:
    """Ray for one run: `submit(unit)` and `submit_train(...)` return concurrent.futures.Futures, so the
    runner waits on them as on its process pools' (harness/runner.py)."""

    def __init__(self, opts: RayOptions) -> None:
        if opts.address is None and opts.num_cpus < 1:
            raise ConfigError(f"--workers must be at least 1, got {opts.num_cpus}")
        ray = self.ray = _ray()
        self.started = not ray.is_initialized()
        if self.started:
            # Joining a cluster takes its address alone: Ray refuses resources or a dashboard setting there.
            kwargs = ({"address": opts.address} if opts.address is not None
                      else {"num_cpus": opts.num_cpus, "include_dashboard": False})
            try:
                ray.init(logging_level="warning", **kwargs)
            except (ConnectionError, RuntimeError) as e:
                if opts.address is None:
                    raise ConfigError(f"--executor ray could not start a local Ray instance: {e}") from None
                raise ConfigError(f"--address {opts.address!r}: no Ray cluster to join ({e}); start one with "
                                  "`ray start --head`, or leave --address out for a local instance") from None
        self.gpu = on_gpu()
        self._eval = ray.remote(_evaluate)
        self._train = ray.remote(_train)
        self._refs: list = []  # every task sent: those still running are cancelled at close

    def cpus(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def submit(self, unit: EvalUnit) -> Future:
        res = unit_resources(unit.method, training=False, gpu=self.gpu)
        ref = self._eval.options(**res, max_retries=0).remote(unit, res["num_cpus"])
        out: Future = Future()

        def settle(f: Future) -> None:
            from harness.episode import fault_record
            from harness.executors import Outcome

            try:
                out.set_result(f.result())
            except self.ray.exceptions.RayTaskError as e:  # the harness raised outside _attempt's guard
                out.set_result(Outcome(unit, "error", error=str(e)))
            except self.ray.exceptions.RayError as e:  # the worker process died (segfault, OOM killer)
                fault = EpisodeFault("worker_died", f"the Ray worker running the unit died: {type(e).__name__}: {e}")
                out.set_result(Outcome(unit, "ok", record=fault_record(unit, fault)))

        self._refs.append(ref)
        ref.future().add_done_callback(settle)
        return out

    def submit_train(self, job: list, run_dir: Path, cache_dir: Path, wait_for_parts: bool) -> Future:
        res = unit_resources(job[0].method, training=True, gpu=self.gpu)
        ref = self._train.options(**res, max_retries=0).remote(
            job, Path(run_dir).resolve(), Path(cache_dir).resolve(), wait_for_parts, res["num_cpus"])
        self._refs.append(ref)
        return ref.future()

    def close(self) -> None:
        """Cancel what is still running (a run stopped early: on a shared cluster its tasks would go on),
        then shut down the instance this run started."""
        _, running = self.ray.wait(self._refs, num_returns=len(self._refs), timeout=0) if self._refs else ([], [])
        for ref in running:
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # already finished, or the cluster is gone: nothing left to stop
                pass
        if self.started:
            self.ray.shutdown()

    def __enter__(self) -> "RayCluster":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RayExecutor:
    """Evaluation units only (the runner trains first, or pipelines through RayCluster itself)."""

    def __init__(self, opts: RayOptions) -> None:
        _ray()  # refuse at once where Ray is missing, before any unit starts
        self.opts = opts

    def map(self, units: list[EvalUnit]) -> Iterator:
        if not units:  # a resumed run with nothing left: no cluster to start or join
            return
        with RayCluster(self.opts) as cluster:
            for fut in as_completed([cluster.submit(u) for u in units]):
                yield fut.result()
