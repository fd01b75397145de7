"""Running one evaluation unit: a fresh policy in the unit's task from the unit's seed, through the one
episode loop (tasks/rollout.py). Simulators and methods are cached per worker process and keyed by
what determines them; per-episode state lives only in the Policy made for the episode."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from harness.catalog import METHODS, TASKS
from harness.core.api import PAPER_FRAMES, STEPS_PER_CHUNK_STEP, WORLD_MODEL, Episode, Policy, PrivilegedAccess
from harness.core.errors import EpisodeFault
from harness.episode_metrics import BLIND_SEEDS, action_error, blind_rows
from harness.units import EvalUnit
from harness.wall_clock import wall_clock_limit
from tasks.base import Task, TaskOptions
from tasks.rollout import Rollout


@dataclass
class WorkerState:
    tasks: dict[tuple, Task] = field(default_factory=dict)
    methods: dict[tuple, object] = field(default_factory=dict)
    expert_chunks: dict[tuple, object] = field(default_factory=dict)
    blind: dict[tuple, object] = field(default_factory=dict)
    recordings: dict[tuple, dict] = field(default_factory=dict)  # gen4d: the last recorded episode's truth
    i3d: tuple = (None, None)  # gen4d with FVD: (path, the loaded TorchScript I3D)
    on_limit_start: Callable[[], None] | None = None  # a worker: tells its parent a unit's clock started

    def limit(self, unit: EvalUnit):
        """The unit's wall-clock limit (its suite's `episode_timeout_s`) from here on."""
        return wall_clock_limit(unit.timeout_s, self.on_limit_start)

    def task(self, name: str, regime: str, render: bool, image_size: tuple[int, int], role: str = "episode") -> Task:
        """The worker's simulator for (task, regime, render, size); `role` "shadow" is a second copy for
        privileged access, which must never reset the episode's simulator."""
        key = (name, regime, render, tuple(image_size), role)
        if key not in self.tasks:
            cls = TASKS.get(name)
            self.tasks[key] = cls(TaskOptions(render=render, image_size=tuple(image_size), regime=regime))
        return self.tasks[key]

    def method(self, unit: EvalUnit):
        # A trained method is one checkpoint per (config, task): key on the checkpoint too.
        key = (unit.config_hash, unit.checkpoint)
        if key not in self.methods:
            cls = METHODS.get(unit.method)
            method = cls(cls.Config(**unit.config))
            if unit.checkpoint:
                method.load(Path(unit.checkpoint))
            self.methods[key] = method
        return self.methods[key]

    def expert_rows(self, unit: EvalUnit, seed: int | None = None):
        """The scripted expert's ee_pose chunk from `seed` (default: the unit's), in a camera-less copy
        of the task; once per (task, seed)."""
        seed = unit.seed if seed is None else seed
        key = (unit.task, seed)
        if key not in self.expert_chunks:
            from tasks.control import expert_ee_chunk

            cls = TASKS.get(unit.task)
            shadow = self.task(unit.task, cls.regimes[0], False, unit.image_size, role="shadow")
            self.expert_chunks[key] = expert_ee_chunk(shadow, seed)[0]
        return self.expert_chunks[key]

    def blind_rows(self, unit: EvalUnit):
        """The mean expert chunk over the unit's training seeds (a method trained on no demos: the first
        BLIND_SEEDS training seeds), the blind floor of action_error."""
        first, count = unit.train_seeds if unit.train_seeds and unit.train_seeds[1] else (0, BLIND_SEEDS)
        key = (unit.task, first, count)
        if key not in self.blind:
            self.blind[key] = blind_rows([self.expert_rows(unit, s) for s in range(first, first + count)])
        return self.blind[key]

    def drop_task(self, task: Task) -> None:
        """Close a simulator a fault may have left in a bad state; the next unit builds a fresh one."""
        for key in [k for k, v in self.tasks.items() if v is task]:
            del self.tasks[key]
        try:
            task.close()
        except Exception:  # closing a crashed simulator may raise again: it is dropped either way
            pass

    def close(self) -> None:
        for t in self.tasks.values():
            t.close()
        self.tasks.clear()


class EpisodeAccess(PrivilegedAccess):
    """Privileged access for one episode: the task's scripted expert from the episode's seed, and its
    rendered future, run in this worker's own copy of the task (never the episode's simulator)."""

    def __init__(self, state: WorkerState, task: Task, unit: EvalUnit) -> None:
        self.state, self.task, self.unit = state, task, unit

    def expert(self) -> Policy:
        from tasks.chunks import expert_policy

        return expert_policy(self.task, self.unit.seed)

    def expert_future(self, start: int, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> dict:
        from tasks.chunks import expert_chunk

        # Geometry does not depend on the appearance regime (tests/test_regimes.py), so a rendered copy
        # in the task's first regime serves every regime.
        cls = TASKS.get(self.unit.task)
        shadow = self.state.task(self.unit.task, cls.regimes[0], True, self.unit.image_size, role="shadow")
        return expert_chunk(shadow, self.unit.seed, frames, stride, start=start)


def run_unit(unit: EvalUnit, state: WorkerState) -> dict:
    """The unit's record. Its wall-clock limit covers the episode and its scoring, not the worker's first
    build of the simulator and the method (world-model and replay units: the whole unit)."""
    if unit.capability == WORLD_MODEL:
        from harness.gen4d import run_world_model_unit

        with state.limit(unit):
            return run_world_model_unit(unit, state)
    if unit.replay_source is not None:
        from harness.replay import run_replay_unit

        with state.limit(unit):
            return run_replay_unit(unit, state)
    return _run_episode(unit, state)


def _run_episode(unit: EvalUnit, state: WorkerState) -> dict:
    t0 = time.perf_counter()
    method = state.method(unit)
    # A recording shows the camera even for a method that does not look (rendering changes no outcome).
    task = state.task(unit.task, unit.regime, type(method).needs_images or bool(unit.record_dir), unit.image_size)
    spec = task.spec
    episode = Episode(unit.seed, EpisodeAccess(state, task, unit) if method.uses_privileged() else None)
    executed = []  # the end effector's path, for a recording
    sim, make_policy, faults = task, (lambda: method.policy(spec, episode)), ()
    if os.environ.get("HARNESS_FAULTS"):  # fault injection (harness/faults.py): tests of the handling below
        from harness.faults import inject

        sim, make_policy, faults = inject(unit, task, make_policy)
    roll = Rollout(sim, make_policy, unit.seed, observe_every_step=bool(unit.record_dir))
    with state.limit(unit):
        try:
            if unit.record_dir:
                from tasks.control import ee_converter

                conv = ee_converter(task)
                for step in roll:
                    executed.append(conv.position(step.result.obs))
            else:
                roll.run()
        except EpisodeFault as e:
            # The simulator or the policy failed (a remote server down, slow or answering garbage among
            # them, after the client's own retries): the episode failed, for that reason; the run goes on.
            if e.reason in REBUILD_AFTER:
                state.drop_task(task)
            return fault_record(unit, e, steps=roll.steps, chunks=roll.chunks, horizon=spec.horizon,
                                wall_s=time.perf_counter() - t0, timings=roll.timings)
        if "harness_error" in faults:
            from harness.faults import InjectedFault

            raise InjectedFault("injected harness error after the episode")
        metrics = {}
        if "action_error" in unit.metrics and TASKS.get(unit.task).expert is not None:
            from tasks.control import ee_converter

            start = ee_converter(task).position(roll.first_obs)
            metrics.update(action_error(roll.first_chunk, start, state.expert_rows(unit), state.blind_rows(unit)))
        if unit.record_dir:
            record_episode(unit, roll.first_obs, roll.policy.recording(), roll.first_chunk, np.asarray(executed), None,
                           roll.success)
        return {
            **_identity(unit), "success": roll.success, "steps": roll.steps, "chunks": roll.chunks,
            "horizon": spec.horizon, "failure": None if roll.success else "timeout",
            "policy_info": roll.policy.episode_info(), **({"metrics": metrics} if metrics else {}),
            "wall_s": round(time.perf_counter() - t0, 4),
            "timings": {k: round(v, 4) for k, v in roll.timings.items()},
        }


REBUILD_AFTER = ("sim_crash", "sim_hang", "nan_obs")  # faults after which the worker's simulator is rebuilt


def fault_record(unit: EvalUnit, fault: EpisodeFault, steps: int = 0, chunks: int = 0, horizon: int | None = None,
                 wall_s: float = 0.0, timings: dict | None = None) -> dict:
    """The record of an episode a fault ended: failed, `failure` the fault's reason, `fault` what happened."""
    return {**_identity(unit), "success": False if unit.capability != WORLD_MODEL else None, "steps": steps,
            "chunks": chunks, "horizon": horizon, "failure": fault.reason, "fault": fault.detail, "policy_info": {},
            "wall_s": round(wall_s, 4), "timings": {k: round(v, 4) for k, v in (timings or {}).items()}}


def record_episode(unit: EvalUnit, first_obs, predicted, chunk, executed, truth: dict | None,
                   success: bool | None) -> None:
    """Write the unit's rerun recording (`harness run --record`; `harness view RUN UNIT` opens it)."""
    from harness.recording import EpisodeRecording, write_recording

    rec = EpisodeRecording.from_episode(
        unit.unit_id, label=unit.label, task=unit.task, seed=unit.seed, first_obs=first_obs, rollout=predicted,
        chunk=chunk, executed_ee=executed if executed is not None and len(executed) else None, truth=truth,
        success=success)
    write_recording(Path(unit.record_dir) / f"{unit.unit_id}.rrd", rec)


def _identity(unit: EvalUnit) -> dict:
    """The fields of an episode record that name its unit."""
    return {
        "unit_id": unit.unit_id, "suite": unit.suite, "suite_version": unit.suite_version,
        "profile": unit.profile, "method": unit.method, "label": unit.label, "variant": unit.variant,
        "config_hash": unit.config_hash, "task": unit.task, "robot": unit.robot,
        "simulator": unit.simulator, "regime": unit.regime, "seed": unit.seed, "episode": unit.episode,
    }


# Fields that differ between two runs of the same unit (everything else must be identical).
TIMING_FIELDS = frozenset({"wall_s", "timings", "finished_at", "worker"})


def without_timings(record: dict) -> dict:
    """A record as two runs of its unit must give it (tests/test_determinism.py): TIMING_FIELDS dropped, and
    of a policy's `policy_info` its seconds (keys ending `_s`) and cache hits (keys starting `cached`),
    which say how long the numbers took and whether a cache held them, not what they are."""
    out = {k: v for k, v in record.items() if k not in TIMING_FIELDS}
    if isinstance(out.get("policy_info"), dict):
        out["policy_info"] = {k: v for k, v in out["policy_info"].items()
                              if not (k.endswith("_s") or k.startswith("cached"))}
    return out
