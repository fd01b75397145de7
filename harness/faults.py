"""Fault injection, for proving that a run survives faults (tests/test_faults.py, docs/reliability.md):
`HARNESS_FAULTS=plan.json harness run ...` makes chosen units meet a fault -- in their real simulator
and their real policy, wrapped -- so the runner's handling of each is exercised on the real path. Worker
processes inherit the variable, so the same plan reaches every executor.

The plan is a JSON list of entries: {"label": ..., "task": ..., "seed": ..., "fault": ..., "at_step": 0,
"times": null}. label / task / seed select units (each optional; an entry with none matches every unit);
`at_step` is the control step (sim faults) or chunk (policy faults) where it strikes; `times`, how many
of the matching units' tries it strikes in this process (null: every try), so a retried unit can pass."""

from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.core.api import ActionChunk, Observation, Policy
from harness.core.errors import ConfigError

ENV = "HARNESS_FAULTS"
SIM_FAULTS = {
    "sim_crash": "the simulator's step raises",
    "sim_hang": "the simulator's step sleeps (interruptible: the episode's SIGALRM ends it)",
    "sim_hang_hard": "the simulator's step sleeps with SIGALRM blocked, as code stuck in C does (only the "
                     "process executor's parent can end it)",
    "nan_obs": "the simulator's observation holds NaN",
    "segfault": "the process running the episode dies of SIGSEGV (a worker: process or ray executor only)",
}
POLICY_FAULTS = {
    "policy_raise": "the policy's act raises",
    "policy_nan": "the policy returns a chunk of NaN",
    "policy_shape": "the policy returns rows one value too wide",
    "policy_out_of_box": "the policy returns actions far outside the task's box",
}
HARNESS_FAULTS = {"harness_error": "the harness's own code raises after the episode (a retry may pass)"}
FAULTS = {**SIM_FAULTS, **POLICY_FAULTS, **HARNESS_FAULTS}
ENTRY_KEYS = {"label", "task", "seed", "fault", "at_step", "times"}


class InjectedFault(RuntimeError):
    """What an injected crash raises: never caught as anything else."""


@dataclass(frozen=True)
class Fault:
    fault: str
    label: str | None = None
    task: str | None = None
    seed: int | None = None
    at_step: int = 0
    times: int | None = None

    def matches(self, unit) -> bool:
        return ((self.label is None or unit.label == self.label) and (self.task is None or unit.task == self.task)
                and (self.seed is None or unit.seed == self.seed))


def load_plan(path: Path) -> list[Fault]:
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{ENV}={path}: not a readable JSON file of fault entries: {e}") from None
    if not isinstance(raw, list):
        raise ConfigError(f"{path}: expected a JSON list of fault entries, got {type(raw).__name__}")
    out = []
    for i, e in enumerate(raw):
        if not isinstance(e, dict) or set(e) - ENTRY_KEYS:
            raise ConfigError(f"{path}: entry {i}: a mapping with keys among {sorted(ENTRY_KEYS)}, got {e!r}")
        if e.get("fault") not in FAULTS:
            raise ConfigError(f"{path}: entry {i}: field 'fault': one of {sorted(FAULTS)}, got {e.get('fault')!r}")
        for key, typ in (("label", str), ("task", str), ("seed", int), ("at_step", int), ("times", int)):
            if e.get(key) is not None and (not isinstance(e[key], typ) or isinstance(e[key], bool)):
                raise ConfigError(f"{path}: entry {i}: field {key!r}: expected {typ.__name__}, got {e[key]!r}")
        out.append(Fault(**{k: v for k, v in e.items() if v is not None}))
    return out


_STRUCK: dict[Fault, int] = {}  # tries each entry has struck in this process (for `times`)


def faults_for(unit) -> list[Fault]:
    """The planned faults that strike this try of the unit (none without HARNESS_FAULTS)."""
    path = os.environ.get(ENV)
    if not path:
        return []
    hits = []
    for f in load_plan(Path(path)):
        if f.matches(unit) and (f.times is None or _STRUCK.get(f, 0) < f.times):
            _STRUCK[f] = _STRUCK.get(f, 0) + 1
            hits.append(f)
    return hits


def inject(unit, task, make_policy):
    """The unit's task and policy factory with this try's planned faults wrapped in, and the faults' names."""
    faults = faults_for(unit)
    for f in faults:
        if f.fault in SIM_FAULTS:
            task = FaultyTask(task, f)
        elif f.fault in POLICY_FAULTS:
            make_policy = (lambda inner, f: lambda: FaultyPolicy(inner(), f, task.spec))(make_policy, f)
    return task, make_policy, tuple(f.fault for f in faults)


class FaultyTask:
    """The real task, with its step faulted at `at_step` (everything else passes through)."""

    def __init__(self, task, fault: Fault) -> None:
        self._task, self._fault, self._steps = task, fault, 0

    def __getattr__(self, name):
        return getattr(self._task, name)

    def reset(self, seed: int) -> Observation:
        self._steps = 0
        return self._task.reset(seed)

    def step(self, action, observe: bool = True):
        k, self._steps = self._steps, self._steps + 1
        if k != self._fault.at_step:
            return self._task.step(action, observe=observe)
        kind = self._fault.fault
        if kind == "sim_crash":
            raise InjectedFault(f"injected simulator crash at step {k}")
        if kind == "sim_hang":
            time.sleep(3600)
        if kind == "sim_hang_hard":
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
            time.sleep(3600)
        if kind == "segfault":
            import multiprocessing as mp

            from harness.ray_executor import in_ray_worker

            if mp.parent_process() is None and not in_ray_worker():
                raise ConfigError("fault 'segfault' kills the process running the episode: inject it under "
                                  "--executor process or ray only")
            os.kill(os.getpid(), signal.SIGSEGV)
        result = self._task.step(action, observe=observe)
        obs = result.obs
        bad = Observation(**{**vars(obs), "proprio": np.full_like(obs.proprio, np.nan)})
        return type(result)(**{**vars(result), "obs": bad})


class FaultyPolicy(Policy):
    """The real policy, with its `at_step`-th chunk faulted."""

    def __init__(self, policy: Policy, fault: Fault, spec) -> None:
        self._policy, self._fault, self._spec, self._chunks = policy, fault, spec, 0

    def reset(self, obs) -> None:
        self._policy.reset(obs)

    def episode_info(self) -> dict:
        return self._policy.episode_info()

    def act(self, obs) -> ActionChunk:
        chunk = self._policy.act(obs)
        k, self._chunks = self._chunks, self._chunks + 1
        if k != self._fault.at_step:
            return chunk
        kind, a = self._fault.fault, chunk.actions
        if kind == "policy_raise":
            raise InjectedFault(f"injected policy error at chunk {k}")
        if kind == "policy_nan":
            a = np.full_like(a, np.nan)
        elif kind == "policy_shape":
            a = np.concatenate([a, a[:, :1]], axis=1)
        elif kind == "policy_out_of_box":
            if chunk.control != self._spec.control:
                raise ConfigError(f"fault 'policy_out_of_box' needs a policy acting in the task's own control "
                                  f"({self._spec.control!r}); this one returned {chunk.control!r}")
            hi = np.abs(np.asarray(self._spec.action_high, np.float32))
            a = np.broadcast_to(100.0 * np.where(np.isfinite(hi), hi, 1.0) + 100.0, a.shape).copy()
        return ActionChunk(a, chunk.control, chunk.dt)
