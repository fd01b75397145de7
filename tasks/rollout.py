"""The one episode loop: a policy acting in a task from a seed, chunk by chunk, until success or the
horizon. The runner's episodes, the experts' demos and 4D futures, and chunk replays all run here.

A chunk in the task's own control runs one row per control step. A chunk in the ee_pose convention
(EE_CONTROL) is converted row by row to the task's control by its simulator's controller
(tasks/control.py), each row held `dt / control_dt` control steps. Cameras render only on the last
control step of a chunk (where the policy plans next: a policy reads images in `act` alone, and the
physics is the same either way), or on every step for recordings (`observe_every_step`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from harness.core.api import EE_CONTROL, ActionChunk, Observation, Policy
from tasks.base import StepResult, Task
from tasks.control import ee_converter


@dataclass(frozen=True)
class Step:
    obs: Observation  # what the action was chosen on (the frame a recording pairs with it)
    action: np.ndarray  # the native action executed
    result: StepResult  # the step's outcome and the next observation


@dataclass
class Rollout:
    """One episode. Iterate it for its steps (or call `run()`); afterwards `success`, `steps`,
    `chunks`, `policy`, `first_obs`, `first_chunk` and `timings` (reset_s, policy_s, sim_s) describe it.

    `settle`: control steps the episode goes on after its first success (0: it ends there), so a
    recording ends where the expert was going rather than on the success threshold (tasks/chunks.py).
    `success` is whether it succeeded at any step."""

    task: Task
    make_policy: Callable[[], Policy]
    seed: int
    settle: int = 0
    observe_every_step: bool = False
    success: bool = False
    steps: int = 0
    chunks: int = 0
    policy: Policy | None = None
    first_obs: Observation | None = None
    first_chunk: ActionChunk | None = None
    timings: dict = field(default_factory=lambda: {"reset_s": 0.0, "policy_s": 0.0, "sim_s": 0.0})

    def __post_init__(self) -> None:
        if self.settle < 0:
            raise ValueError(f"settle {self.settle}: control steps after the first success, 0 or more")

    def run(self) -> "Rollout":
        for _ in self:
            pass
        return self

    def __iter__(self) -> Iterator[Step]:
        task, spec, clock = self.task, self.task.spec, time.perf_counter
        t = clock()
        obs = self.first_obs = task.reset(self.seed)
        self.timings["reset_s"] += clock() - t
        t = clock()
        policy = self.policy = self.make_policy()
        if not isinstance(policy, Policy):
            raise TypeError(f"{type(policy).__qualname__} is not a harness.core.api.Policy: policies subclass "
                            "Policy (act(obs) -> ActionChunk; reset and episode_info are optional)")
        policy.reset(obs)
        self.timings["policy_s"] += clock() - t
        left = None  # control steps still to run once the episode has succeeded
        while self.steps < spec.horizon:
            t = clock()
            chunk = policy.act(obs)
            self.timings["policy_s"] += clock() - t
            self.chunks += 1
            if self.first_chunk is None:
                self.first_chunk = chunk
            ee = _check_chunk(chunk, spec, type(policy).__qualname__)
            conv = ee_converter(task) if ee else None
            repeat = max(1, round(chunk.dt / spec.control_dt)) if ee else 1
            last = len(chunk.actions) - 1
            t = clock()
            for i, row in enumerate(chunk.actions):
                for r in range(repeat):
                    action = conv.native(row, obs) if ee else np.asarray(row, np.float32)
                    observe = self.observe_every_step or (i == last and r == repeat - 1)
                    result = task.step(action, observe=observe)
                    self.steps += 1
                    self.timings["sim_s"] += clock() - t
                    yield Step(obs, action, result)
                    t = clock()
                    obs = result.obs
                    if result.success and left is None:
                        self.success, left = True, self.settle + 1
                    if left is not None:
                        left -= 1
                        if left <= 0:
                            return
                    if self.steps >= spec.horizon:
                        return
            self.timings["sim_s"] += clock() - t


def _check_chunk(chunk: ActionChunk, spec, who: str) -> bool:
    """Whether the chunk is in EE_CONTROL (to convert); refuses what the task cannot execute."""
    if not isinstance(chunk, ActionChunk):
        raise TypeError(f"{who}.act returned {type(chunk).__qualname__}, not an ActionChunk")
    ee = chunk.control == EE_CONTROL and spec.control != EE_CONTROL
    if chunk.control != spec.control and not ee:
        raise ValueError(f"{who} returned actions in {chunk.control!r}; {spec.name} executes {spec.control!r} "
                         f"(or {EE_CONTROL!r})")
    if len(chunk) == 0:
        raise ValueError(f"{who} returned an empty chunk; a policy that has nothing more to do holds its pose")
    return ee
