"""The one interface over every simulator: a Task builds its environment once and then runs
episodes (`reset(seed)` / `step(action)`), each giving an `Observation`.

A Task object holds simulator state and belongs to one worker; the runner keeps one per
(task, regime, render) in each worker and resets it per episode. Seeds fully determine the
initial state: `reset(seed)` never depends on what ran before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from harness.core.api import Observation, TaskInfo, TaskSpec
from harness.core.errors import ConfigError

REGIMES = ("id", "ood-env", "ood-task")


@dataclass(frozen=True)
class TaskOptions:
    render: bool = False  # build cameras and fill rgb / depth / xyz / robot_mask
    image_size: tuple[int, int] = (128, 128)  # (H, W)
    regime: str = "id"


@dataclass(frozen=True)
class StepResult:
    obs: Observation
    success: bool


class Task:
    """Subclasses set the class attributes and implement `_build`, `reset`, `step`, `close`."""

    name: ClassVar[str]
    simulator: ClassVar[str]
    robot: ClassVar[str]
    instruction: ClassVar[str]
    horizon: ClassVar[int]
    control: ClassVar[str]
    # Seen tasks run in id (and ood-env where the adapter randomises appearance); unseen in ood-task.
    regimes: ClassVar[tuple[str, ...]] = ("id",)
    # "module:Class" of this task's scripted expert, a Policy built as Class(task_cls, spec, seed).
    expert: ClassVar[str | None] = None
    expert_args: ClassVar[dict] = {}  # keyword arguments of that expert for this task
    # The paper's task this one plays the role of (e.g. "robocasa/OpenDrawer"), for `harness compare`.
    paper_task: ClassVar[str | None] = None
    # Bump when a change to the adapter changes episode outcomes: it is part of every unit id.
    version: ClassVar[int] = 1

    @classmethod
    def unavailable_reason(cls) -> str | None:
        """What this machine lacks to run the task (checked before any work starts), or None."""
        return None

    def __init__(self, options: TaskOptions = TaskOptions()) -> None:
        if options.regime not in self.regimes:
            raise ConfigError(f"task {self.name!r} does not support regime {options.regime!r}; "
                              f"it supports {list(self.regimes)}")
        self.options = options
        self._build()

    # -- to implement ----------------------------------------------------------------------
    def _build(self) -> None:
        raise NotImplementedError

    @property
    def spec(self) -> TaskSpec:
        raise NotImplementedError

    def reset(self, seed: int) -> Observation:
        raise NotImplementedError

    def step(self, action: np.ndarray, observe: bool = True) -> StepResult:
        """One control step. `observe=False` skips the cameras for this step (the observation then has
        proprio and privileged state only): the physics is the same, and a runner that reads images
        only where a policy plans (the last step of a chunk) saves most of the rendering."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    # -- shared ----------------------------------------------------------------------------
    def check_action(self, action: np.ndarray) -> np.ndarray:
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        spec = self.spec
        if a.shape[0] != spec.action_dim:
            raise ValueError(f"{self.name}: action has {a.shape[0]} values; the {spec.control} "
                             f"control space takes {spec.action_dim}")
        return np.clip(a, spec.action_low, spec.action_high)

    @classmethod
    def info(cls) -> TaskInfo:
        """What a method's plan-time checks may know of this task (no simulator is built)."""
        return TaskInfo(name=cls.name, simulator=cls.simulator, robot=cls.robot, instruction=cls.instruction,
                        control=cls.control, regimes=tuple(cls.regimes), has_expert=cls.expert is not None)

    @classmethod
    def describe(cls) -> dict:
        return {"simulator": cls.simulator, "robot": cls.robot, "instruction": cls.instruction,
                "horizon": cls.horizon, "control": cls.control, "regimes": list(cls.regimes)}
