"""A task as a Gymnasium environment, for training one's own policies outside the harness on the same
tasks, regimes and seeds (harness/gym.py names them and registers them with Gymnasium).

One `step` is one control step of the task. By default it takes the task's own native action
(`spec.control`, a Box from `spec.action_low/high`); with `control="ee_pose"` it takes the harness's
cross-simulator end-effector target [x, y, z, rx, ry, rz, gripper] (harness/core/api.py), converted
each step by the simulator's controller (tasks/control.py), as the harness's episode loop does.
Out-of-box actions are clipped into the box, as `Task.check_action` does for the harness's own
policies; an action of the wrong size or with a non-finite value is refused (ValueError).

Reward is sparse: 1.0 on a step where the task succeeds, else 0.0; that step terminates the episode
(the harness scores an episode by its first success). The episode is truncated at the task's horizon,
where the harness cuts its episodes off. `reset(seed=s)` starts the harness's episode of seed s; a
reset without a seed draws the next seed from the env's generator (so a run is reproducible from its
first seed), within `seed_range`, by default the training seeds below the suites' test seeds.
"""

from __future__ import annotations

import string
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from harness.core.api import EE_CONTROL, Observation
from harness.core.errors import ConfigError
from tasks.base import Task, TaskOptions
from tasks.control import ee_converter

# Printable ASCII: every task's instruction, checked at construction.
INSTRUCTION_CHARSET = string.ascii_letters + string.digits + string.punctuation + " "
INSTRUCTION_MAX_LENGTH = 256
# ee_pose bounds: position in a 2 m box around the world origin (both simulators' arms reach less
# than 1 m from bases placed near it), rotation as an axis-angle vector, gripper -1 open .. +1 closed.
EE_LOW = np.array([-2.0, -2.0, -2.0, -np.pi, -np.pi, -np.pi, -1.0], np.float32)
EE_HIGH = -EE_LOW
# The suites' test seeds start at 100000 (harness/suite.py Seeds): unseeded resets stay below them.
TRAIN_SEED_RANGE = (0, 100_000)


class TaskEnv(gym.Env[dict[str, Any], np.ndarray]):
    """`task_cls` (a Task subclass) as a `gymnasium.Env` with the sim15 observation:
    rgb (H, W, 3) uint8, depth (H, W) float32 metres (0 = no return), xyz (H, W, 3) float32 world
    frame metres (0 where depth is 0: the task's NaN there would fall outside any Box), robot_mask
    (H, W) bool, proprio (D,) float32, instruction str.

    `regime` defaults to the task's first (id for seen tasks, ood-task for unseen ones); `seed`, if
    given, is the seed of the first reset that is called without one. Images default to 64 x 64:
    CPU rendering dominates a step's cost and grows with the pixel count."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, task_cls: type[Task], regime: str | None = None, seed: int | None = None,
                 image_size: tuple[int, int] = (64, 64), render_mode: str | None = None,
                 control: str | None = None, seed_range: tuple[int, int] = TRAIN_SEED_RANGE) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode {render_mode!r}: {task_cls.name} renders {self.metadata['render_modes']}")
        if control not in (None, task_cls.control, EE_CONTROL):
            raise ConfigError(f"control {control!r}: {task_cls.name} acts in {task_cls.control!r} (its own, the "
                              f"default) or {EE_CONTROL!r}")
        text = task_cls.instruction
        if len(text) > INSTRUCTION_MAX_LENGTH or not set(text) <= set(INSTRUCTION_CHARSET):
            raise ConfigError(f"{task_cls.name}: instruction {text!r} is outside the Text space "
                              f"(printable ASCII, at most {INSTRUCTION_MAX_LENGTH} characters)")
        h, w = (int(v) for v in image_size)
        regime = regime if regime is not None else task_cls.regimes[0]
        # Task.__init__ refuses a regime the task does not run in, naming the ones it does, before it
        # builds a simulator.
        self.task = task_cls(TaskOptions(render=True, image_size=(h, w), regime=regime))
        spec = self.task.spec
        self.regime, self.render_mode, self.control = regime, render_mode, control or spec.control
        self._first_seed, self._seed_range = seed, seed_range
        self.metadata = {**self.metadata, "render_fps": 1.0 / spec.control_dt}
        self._ee = self.control == EE_CONTROL and spec.control != EE_CONTROL
        low, high = (EE_LOW, EE_HIGH) if self._ee else (spec.action_low, spec.action_high)
        self.action_space = spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": spaces.Box(0.0, np.inf, (h, w), np.float32),
            "xyz": spaces.Box(-np.inf, np.inf, (h, w, 3), np.float32),
            "robot_mask": spaces.Box(0, 1, (h, w), np.bool_),
            "proprio": spaces.Box(-np.inf, np.inf, (spec.proprio_dim,), np.float32),
            "instruction": spaces.Text(INSTRUCTION_MAX_LENGTH, charset=INSTRUCTION_CHARSET),
        })
        self._obs: Observation | None = None  # the latest, for render() and the ee_pose converter
        self._seed: int | None = None
        self._steps = 0
        self._closed = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is None and self._first_seed is not None:
            seed, self._first_seed = self._first_seed, None
        super().reset(seed=seed)
        # A given seed is the harness's episode seed itself; otherwise the next one from np_random.
        self._seed = int(seed) if seed is not None else int(self.np_random.integers(*self._seed_range))
        self._obs = self.task.reset(self._seed)
        self._steps = 0
        return self._observation(self._obs), self._info(False)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"{self.task.name}: a {self.control} action is {self.action_space.shape[0]} finite "
                             f"values; got {np.asarray(action).tolist()}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        if self._ee:
            a = ee_converter(self.task).native(a, self._obs)
        result = self.task.step(a)  # the task clips its native action again (Task.check_action)
        self._obs, self._steps = result.obs, self._steps + 1
        success = bool(result.success)
        truncated = not success and self._steps >= self.task.spec.horizon
        return self._observation(result.obs), float(success), success, truncated, self._info(success)

    def render(self) -> np.ndarray | None:
        return None if self._obs is None or self.render_mode is None else self._obs.rgb.copy()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.task.close()

    def _info(self, success: bool) -> dict[str, Any]:
        return {"seed": self._seed, "regime": self.regime, "success": success, "steps": self._steps}

    @staticmethod
    def _observation(obs: Observation) -> dict[str, Any]:
        return {"rgb": obs.rgb, "depth": obs.depth, "xyz": np.nan_to_num(obs.xyz, nan=0.0),
                "robot_mask": obs.robot_mask, "proprio": obs.proprio, "instruction": obs.instruction}
