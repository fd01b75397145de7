"""The one episode loop: a policy acting in a task from a seed, chunk by chunk, until success or the
horizon. The runner's episodes, the experts' demos and 4D futures, and chunk replays all run here.

A chunk in the task's own control runs one row per control step. A chunk in the ee_pose convention
(EE_CONTROL) is converted row by row to the task's control by its simulator's controller
(tasks/control.py), each row held `dt / control_dt` control steps. Cameras render only on the last
control step of a chunk (where the policy plans next: a policy reads images in `act` alone, and the
physics is the same either way), or on every step for recordings (`observe_every_step`).

A fault ends the episode with an EpisodeFault naming it (harness/core/errors.py FAULT_REASONS): the
simulator raising (sim_crash), an observation with a non-finite proprio (nan_obs), the policy raising
(policy_error; remote_error for a remote server) or returning what the task cannot execute (bad_action).
The runner logs such an episode as failed with that reason; demos and replays let it propagate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from harness.core.api import EE_CONTROL, ActionChunk, Observation, Policy
from harness.core.errors import EpisodeFault, RemotePolicyError

EE_WIDTH = 7  # an EE_CONTROL row: [x, y, z, rx, ry, rz] and the gripper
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
        obs = self.first_obs = _observed(_sim(task.reset, self.seed), "reset")
        self.timings["reset_s"] += clock() - t
        t = clock()
        policy = self.policy = _policy_call(self.make_policy, "the method's policy()")
        if not isinstance(policy, Policy):
            raise EpisodeFault("policy_error", f"{type(policy).__qualname__} is not a harness.core.api.Policy: "
                               "policies subclass Policy (act(obs) -> ActionChunk; reset and episode_info are optional)")
        who = type(policy).__qualname__
        _policy_call(lambda: policy.reset(obs), f"{who}.reset")
        self.timings["policy_s"] += clock() - t
        left = None  # control steps still to run once the episode has succeeded
        while self.steps < spec.horizon:
            t = clock()
            chunk = _policy_call(lambda: policy.act(obs), f"{who}.act")
            self.timings["policy_s"] += clock() - t
            self.chunks += 1
            if self.first_chunk is None:
                self.first_chunk = chunk
            ee = _check_chunk(chunk, spec, who)
            conv = ee_converter(task) if ee else None
            repeat = max(1, round(chunk.dt / spec.control_dt)) if ee else 1
            last = len(chunk.actions) - 1
            t = clock()
            for i, row in enumerate(chunk.actions):
                for r in range(repeat):
                    action = conv.native(row, obs) if ee else np.asarray(row, np.float32)
                    observe = self.observe_every_step or (i == last and r == repeat - 1)
                    result = _sim(task.step, action, observe=observe)
                    _observed(result.obs, f"step {self.steps}")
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


def _sim(call, *args, **kwargs):
    """A simulator call; whatever it raises is the simulator's fault (an EpisodeFault passes through)."""
    try:
        return call(*args, **kwargs)
    except EpisodeFault:
        raise
    except Exception as e:
        raise EpisodeFault("sim_crash", f"the simulator raised {type(e).__name__}: {e}") from e


def _observed(obs: Observation, when: str) -> Observation:
    if not np.isfinite(np.asarray(obs.proprio, np.float64)).all():
        raise EpisodeFault("nan_obs", f"the simulator's observation at {when} has a non-finite proprio")
    return obs


def _policy_call(call, who: str):
    """A call into the method; what it raises is the policy's fault (a remote server's: remote_error)."""
    try:
        return call()
    except RemotePolicyError as e:
        raise EpisodeFault("remote_error", e.reason) from e
    except EpisodeFault as e:
        if e.reason == "sim_hang":  # the wall-clock limit struck while the policy was thinking
            raise EpisodeFault("policy_error", f"{who} was still running when {e.detail}") from e
        raise
    except Exception as e:
        raise EpisodeFault("policy_error", f"{who} raised {type(e).__name__}: {e}") from e


def _check_chunk(chunk: ActionChunk, spec, who: str) -> bool:
    """Whether the chunk is in EE_CONTROL (to convert); refuses (bad_action) what the task cannot execute:
    not an ActionChunk, another control, no rows, the wrong width, non-finite values, or, in the task's
    own control, values beyond its box by more than the box's width (the simulators clip smaller
    excursions, which the demos' own converted actions make)."""
    if not isinstance(chunk, ActionChunk):
        raise EpisodeFault("bad_action", f"{who} returned {type(chunk).__qualname__}, not an ActionChunk")
    ee = chunk.control == EE_CONTROL and spec.control != EE_CONTROL
    if chunk.control != spec.control and not ee:
        raise EpisodeFault("bad_action", f"{who} returned actions in {chunk.control!r}; {spec.name} executes "
                           f"{spec.control!r} (or {EE_CONTROL!r})")
    if len(chunk) == 0:
        raise EpisodeFault("bad_action", f"{who} returned an empty chunk; a policy that has nothing more to do "
                           "holds its pose")
    a = chunk.actions
    width = EE_WIDTH if ee else spec.action_dim
    if a.shape[1] != width:
        raise EpisodeFault("bad_action", f"{who} returned rows of {a.shape[1]} values; {spec.name} takes {width} "
                           f"in {chunk.control!r}")
    if not np.isfinite(a).all():
        raise EpisodeFault("bad_action", f"{who} returned a chunk with non-finite values")
    if not ee:
        low, high = np.asarray(spec.action_low, np.float64), np.asarray(spec.action_high, np.float64)
        span = np.where(np.isfinite(high - low), high - low, np.inf)
        off = (a < low - span) | (a > high + span)
        if off.any():
            col = int(np.argwhere(off)[0][1])
            raise EpisodeFault("bad_action", f"{who} returned {float(a[off][0]):g} in action column {col}, beyond "
                               f"the box [{low[col]:g}, {high[col]:g}] by more than its width")
    return ee
