"""The method API: the data types that cross between tasks, methods and the runner.

Every type is a small frozen dataclass of numpy arrays. A `Method` holds what it learned; a `Policy`
is a fresh per-episode object made by `Method.policy(task)`, so parallel episodes never share state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping, Protocol, runtime_checkable

import numpy as np

# Capabilities a method declares and a suite asks for.
POLICY = "policy"
WORLD_MODEL = "world_model"
CAPABILITIES = frozenset({POLICY, WORLD_MODEL})


@dataclass(frozen=True)
class CameraSpec:
    """Pinhole camera: OpenCV intrinsics and the camera-to-world pose (OpenCV axes: x right, y down, z forward)."""

    intrinsics: np.ndarray  # (3, 3) float64
    cam2world: np.ndarray  # (4, 4) float64

    @property
    def world2cam(self) -> np.ndarray:
        return np.linalg.inv(self.cam2world)


@dataclass(frozen=True)
class Observation:
    """One observation. Image fields are None when the task was built without a camera.

    `privileged` holds simulator state (object poses, goal) for scripted experts and oracles only;
    a learned method must not read it.
    """

    proprio: np.ndarray  # (D,) float32
    instruction: str
    rgb: np.ndarray | None = None  # (H, W, 3) uint8
    depth: np.ndarray | None = None  # (H, W) float32, metres along the optical axis; 0 = no return
    xyz: np.ndarray | None = None  # (H, W, 3) float32, world frame, metres
    robot_mask: np.ndarray | None = None  # (H, W) bool
    camera: CameraSpec | None = None
    privileged: Mapping[str, Any] = field(default_factory=dict)

    @property
    def has_images(self) -> bool:
        return self.rgb is not None


@dataclass(frozen=True)
class ActionChunk:
    """A (T, D) block of actions in a named control space, executed one row per control step."""

    actions: np.ndarray  # (T, D) float32
    control: str  # e.g. "pd_joint_pos" (ManiSkill) or "osc_pose_delta" (robosuite)
    dt: float  # seconds per row

    def __post_init__(self) -> None:
        a = np.asarray(self.actions, dtype=np.float32)
        if a.ndim != 2:
            raise ValueError(f"ActionChunk.actions must be (T, D); got shape {a.shape}")
        object.__setattr__(self, "actions", a)

    def __len__(self) -> int:
        return int(self.actions.shape[0])


@dataclass(frozen=True)
class Rollout4D:
    """A world-model prediction: RGB frames and, for 4D models, a world-frame pointmap per frame."""

    rgb: np.ndarray  # (T, H, W, 3) uint8
    xyz: np.ndarray | None = None  # (T, H, W, 3) float32
    robot_mask: np.ndarray | None = None  # (T, H, W) bool


@dataclass(frozen=True)
class TaskSpec:
    """What a method may know about a task before acting: the interface, not the simulator."""

    name: str  # registry name, e.g. "maniskill/PickCube"
    simulator: str  # "maniskill" | "robosuite" | ...
    robot: str
    instruction: str
    horizon: int  # control steps before an episode is cut off
    control: str
    action_dim: int
    action_low: np.ndarray
    action_high: np.ndarray
    control_dt: float
    proprio_dim: int
    image_size: tuple[int, int]  # (H, W)


@runtime_checkable
class Policy(Protocol):
    """Per-episode acting state. Made fresh for each episode; never shared between episodes."""

    def reset(self, obs: Observation) -> None: ...

    def act(self, obs: Observation) -> ActionChunk: ...


@runtime_checkable
class WorldModel(Protocol):
    def generate(self, obs: Observation, instruction: str, horizon: int, seed: int) -> Rollout4D: ...


class Method:
    """Base class of every method. Subclasses set `name`, `Config` and `capabilities`.

    `needs_images`: whether its policies read rgb/depth/xyz/mask. Tasks skip rendering for methods
    that do not, which is most of a simulator's cost on CPU.
    `needs_training`: whether `fit` must run before `policy`.
    """

    name: ClassVar[str] = ""
    Config: ClassVar[type] = type(None)
    capabilities: ClassVar[frozenset[str]] = frozenset()
    needs_images: ClassVar[bool] = False
    needs_training: ClassVar[bool] = False
    # Bumped when a change to a trained method's code changes what training makes; it is part of its
    # units' and training units' ids, so old checkpoints are never reused for new code.
    version: ClassVar[int] = 1
    # "stand-in for X" when this method imitates a system whose weights are not available here.
    stand_in_for: ClassVar[str | None] = None
    # The paper's column this method is compared with (`harness compare`), e.g. "vpp"; None if none.
    paper_key: ClassVar[str | None] = None

    def __init__(self, config: Any | None = None) -> None:
        self.config = config if config is not None else self.Config()

    @classmethod
    def unsupported_reason(cls, task_cls: type) -> str | None:
        """Why this method cannot run `task_cls` (checked before any work starts), or None."""
        return None

    def fit(self, demos: Any, budget: Any, seed: int, progress: Any = None) -> None:
        raise NotImplementedError(f"method {self.name!r} does not train")

    def policy(self, task: TaskSpec, seed: int) -> Policy:
        """A fresh Policy for one episode. `seed` is the episode's seed: a stochastic policy draws from
        it (never from shared state); a privileged expert may rebuild the episode's initial state."""
        raise NotImplementedError(f"method {self.name!r} has no policy capability")

    def world_model(self) -> WorldModel:
        raise NotImplementedError(f"method {self.name!r} has no world_model capability")

    def save(self, directory: Path) -> None:
        raise NotImplementedError(f"method {self.name!r} has nothing to save")

    def load(self, directory: Path) -> None:
        raise NotImplementedError(f"method {self.name!r} has nothing to load")
