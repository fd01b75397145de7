"""Running one evaluation unit: reset the task with the unit's seed, make a fresh policy, execute its
chunks until success or the horizon. Simulators and methods are cached per worker process and keyed
by what determines them; per-episode state lives only in the Policy object made for the episode."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from harness.catalog import METHODS, TASKS
from harness.units import EvalUnit
from tasks.base import Task, TaskOptions
from tasks.control import EE_CONTROL


@dataclass
class WorkerState:
    tasks: dict[tuple, Task] = field(default_factory=dict)
    methods: dict[tuple, object] = field(default_factory=dict)
    converters: dict[int, object] = field(default_factory=dict)

    def task(self, unit: EvalUnit, render: bool) -> Task:
        key = (unit.task, unit.regime, render, tuple(unit.image_size))
        if key not in self.tasks:
            cls = TASKS.get(unit.task)
            self.tasks[key] = cls(TaskOptions(render=render, image_size=tuple(unit.image_size),
                                              regime=unit.regime))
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

    def ee_converter(self, task: Task):
        """The task's ee_pose -> native converter (built once per simulator instance)."""
        if id(task) not in self.converters:
            from tasks.control import ee_converter

            self.converters[id(task)] = ee_converter(task)
        return self.converters[id(task)]

    def close(self) -> None:
        for t in self.tasks.values():
            t.close()
        self.tasks.clear()


def run_unit(unit: EvalUnit, state: WorkerState) -> dict:
    t0 = time.perf_counter()
    method = state.method(unit)
    task = state.task(unit, render=type(method).needs_images)
    spec = task.spec
    timings = {"reset_s": 0.0, "policy_s": 0.0, "sim_s": 0.0}

    t = time.perf_counter()
    obs = task.reset(unit.seed)
    timings["reset_s"] = time.perf_counter() - t
    t = time.perf_counter()
    policy = method.policy(spec, unit.seed)
    policy.reset(obs)
    timings["policy_s"] += time.perf_counter() - t

    steps, success, chunks = 0, False, 0
    while steps < spec.horizon and not success:
        t = time.perf_counter()
        chunk = policy.act(obs)
        timings["policy_s"] += time.perf_counter() - t
        chunks += 1
        # Chunks come in the task's native control or in the cross-simulator ee_pose convention
        # (tasks/control.py), whose rows each hold for chunk.dt / control_dt control steps.
        ee = chunk.control == EE_CONTROL and spec.control != EE_CONTROL
        if chunk.control != spec.control and not ee:
            raise ValueError(f"{unit.method} returned actions in {chunk.control!r}; "
                             f"{unit.task} executes {spec.control!r} (or {EE_CONTROL!r})")
        conv = state.ee_converter(task) if ee else None
        repeat = max(1, round(chunk.dt / spec.control_dt)) if ee else 1
        t = time.perf_counter()
        last = len(chunk.actions) - 1
        for i, row in enumerate(chunk.actions):
            for r in range(repeat):
                # Cameras only where the next chunk is planned: a policy reads images in act() alone,
                # and the physics is the same either way (Task.step).
                observe = i == last and r == repeat - 1
                result = task.step(conv.native(row, obs) if ee else row, observe=observe)
                obs, steps = result.obs, steps + 1
                if result.success or steps >= spec.horizon:  # success at any step ends it (robomimic)
                    break
            success = result.success
            if success or steps >= spec.horizon:
                break
        timings["sim_s"] += time.perf_counter() - t

    info = policy.episode_info() if hasattr(policy, "episode_info") else {}
    return {
        "unit_id": unit.unit_id, "suite": unit.suite, "suite_version": unit.suite_version,
        "profile": unit.profile, "method": unit.method, "label": unit.label, "variant": unit.variant,
        "config_hash": unit.config_hash, "task": unit.task, "robot": unit.robot,
        "simulator": unit.simulator, "regime": unit.regime, "seed": unit.seed,
        "episode": unit.episode, "success": success, "steps": steps, "chunks": chunks,
        "horizon": spec.horizon, "failure": None if success else "timeout",
        "policy_info": info,
        "wall_s": round(time.perf_counter() - t0, 4),
        "timings": {k: round(v, 4) for k, v in timings.items()},
    }


# Fields that differ between two runs of the same unit (everything else must be identical).
TIMING_FIELDS = frozenset({"wall_s", "timings", "finished_at", "worker"})
