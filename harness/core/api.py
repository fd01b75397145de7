"""The method API: everything that crosses between tasks, methods and the harness, and everything a
method receives from the harness or may define for it.

Data types are small frozen dataclasses of numpy arrays. A `Method` holds what it learned; a `Policy`
is a fresh per-episode object made by `Method.policy(task, episode)`, so parallel episodes never
share state. A `Method` subclass is checked when it is made (its `name`, `Config`, `capabilities`
and the members those capabilities need): an incomplete one fails at import with what is missing.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping

import numpy as np

from harness.core.geometry import CameraSpec

# Capabilities a method declares and a suite asks for.
POLICY = "policy"
WORLD_MODEL = "world_model"
CAPABILITIES = frozenset({POLICY, WORLD_MODEL})

# The cross-simulator action convention (tasks/control.py executes it): an end-effector target in the
# world frame [x, y, z, rx, ry, rz] (axis-angle) plus the gripper (-1 open, +1 closed), each row held
# for STEPS_PER_CHUNK_STEP control steps. A chunk is PAPER_FRAMES rows, the paper's clip length.
EE_CONTROL = "ee_pose"
STEPS_PER_CHUNK_STEP = 2
PAPER_FRAMES = 49

__all__ = ["CAPABILITIES", "POLICY", "WORLD_MODEL", "EE_CONTROL", "STEPS_PER_CHUNK_STEP", "PAPER_FRAMES",
           "CameraSpec", "Observation", "ActionChunk", "Rollout4D", "TaskSpec", "TaskInfo", "Policy",
           "WorldModel", "PrivilegedAccess", "Episode", "DemoSet", "VideoCorpus", "PartsCache", "TrainRequest",
           "Method"]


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
    xyz: np.ndarray | None = None  # (H, W, 3) float32, world frame, metres: geometry.depth_to_xyz(depth, camera)
    robot_mask: np.ndarray | None = None  # (H, W) bool
    camera: CameraSpec | None = None
    privileged: Mapping[str, Any] = field(default_factory=dict)

    @property
    def has_images(self) -> bool:
        return self.rgb is not None


@dataclass(frozen=True)
class ActionChunk:
    """A (T, D) block of actions in a named control space, executed one row per control step (a row
    in EE_CONTROL is held for `dt / control_dt` control steps)."""

    actions: np.ndarray  # (T, D) float32
    control: str  # the task's own control (e.g. "pd_joint_pos", "osc_pose_delta") or EE_CONTROL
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


@dataclass(frozen=True)
class TaskInfo:
    """What the plan knows of a task before any simulator starts (`Method.unsupported_reason`)."""

    name: str
    simulator: str
    robot: str
    instruction: str
    control: str
    regimes: tuple[str, ...]
    has_expert: bool  # a scripted expert exists (demos can be recorded; privileged access can run it)


class Policy(ABC):
    """Per-episode acting state. Made fresh for each episode by `Method.policy`; never shared."""

    def reset(self, obs: Observation) -> None:
        """The episode's first observation, before the first `act`."""

    @abstractmethod
    def act(self, obs: Observation) -> ActionChunk:
        """The next chunk of actions from the newest observation."""

    def episode_info(self) -> dict:
        """Per-episode diagnostics (timings, counters) logged in the record's `policy_info`."""
        return {}

    def recording(self) -> "Rollout4D | None":
        """What this episode's policy predicted to act on, for `harness run --record` (e.g. the 4D rollout
        of its first plan, with the robot mask it found); None: nothing beyond its actions."""
        return None


class WorldModel(ABC):
    """A method's 4D predictor (the `world_model` capability)."""

    @abstractmethod
    def generate(self, obs: Observation, instruction: str, horizon: int, seed: int) -> Rollout4D: ...


class PrivilegedAccess(ABC):
    """What the harness offers a privileged policy (`Method.uses_privileged`) for one episode: the
    task's scripted expert from the episode's seed. Learned methods never receive it."""

    @abstractmethod
    def expert(self) -> Policy:
        """A fresh scripted expert of the task for this episode's seed."""

    @abstractmethod
    def expert_future(self, start: int, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> dict:
        """The expert's rendered future from this seed, in the chunk time base from control step
        `start`: rgb, xyz, robot_mask, valid (T, H, W[, 3]), state, ee_pose (T, 7), camera, success."""


@dataclass(frozen=True)
class Episode:
    """What the harness hands `Method.policy` for one episode."""

    seed: int  # the episode's seed: a stochastic policy draws from it, never from shared state
    privileged: PrivilegedAccess | None = None  # only for methods whose uses_privileged() is true


class DemoSet(ABC):
    """A training set of recorded demos (a LeRobot v3 folder), read through the harness."""

    @property
    @abstractmethod
    def key(self) -> str:
        """A content id of the demos: part keys built from them include it."""

    @property
    @abstractmethod
    def path(self) -> Path:
        """Where the demos are (for provenance)."""

    @property
    @abstractmethod
    def instruction(self) -> str:
        """The instruction of a single-task set (a multi-task set's chunks each carry their own)."""

    @property
    def tasks(self) -> tuple[str, ...]:
        """The tasks the demos are of (one for a per-task training set)."""
        return ()

    @abstractmethod
    def chunks(self, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> list[dict]:
        """Each demo's first chunk in the chunk time base: rgb, xyz, robot_mask, valid (T, H, W[, 3]),
        state (T, D), ee_pose (T, 7), episode_index, intrinsics, cam2world, and (in a multi-task set)
        task and instruction. Read-only arrays, read once per process while the folder is unchanged."""


class VideoCorpus(ABC):
    """A pretraining corpus (the role of DROID and BridgeData V2): RGB + XYZ clips of tasks and arms other
    than the evaluated ones, with their instructions; no actions. Read through the harness."""

    @property
    @abstractmethod
    def key(self) -> str:
        """A content id of the corpus: parts pretrained on it include it in their keys."""

    @property
    @abstractmethod
    def name(self) -> str: ...

    @abstractmethod
    def clips(self, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> list[dict]:
        """Each clip in the chunk time base: rgb, xyz, valid (T, H, W[, 3]), intrinsics, cam2world,
        instruction, source (the task or dataset it came from), success (the recorded run's)."""


class PartsCache(ABC):
    """Content-addressed folders for trained parts that several configs, variants and runs share."""

    @abstractmethod
    def get_or_build(self, kind: str, key: Mapping[str, Any], build: Callable[[Path], None]) -> Path:
        """The folder of part (kind, key). If no process has built it, `build(folder)` fills a fresh
        temporary folder that becomes it only once build returns (a crash leaves nothing reusable);
        a part another process is building is waited for, never built twice."""


@dataclass(frozen=True)
class TrainRequest:
    """What `Method.fit` receives."""

    task: str  # the training set: a task's registry name (per-task scope) or the set's name (e.g. sim15/seen)
    demos: DemoSet  # recorded from the suite's training seeds, of every task in the set
    parts: PartsCache
    out: Path  # where the checkpoint goes (`Method.load` reads it back)
    image_size: tuple[int, int]
    seed: int  # the first training seed: every random draw of training derives from it
    log: Callable[[str], None] = print
    # The suite's pretraining corpus (`pretrain:`), for methods with a pretrained backbone; None: none.
    pretrain: VideoCorpus | None = None


@dataclass(frozen=True)
class Resources:
    """What one unit of a method holds while it runs, for executors that schedule by resources (Ray) and
    for `harness plan`'s cost. `gpus` count only when the run's device is a GPU (POINTACTION_DEVICE);
    on the CPU profiles every unit takes its `cpus` alone. Fractions share a device between units."""

    cpus: float = 1.0  # an evaluation unit (one episode, or one 4D rollout)
    gpus: float = 0.0
    train_cpus: float = 1.0  # a training unit (one fit)
    train_gpus: float = 0.0

    def problems(self) -> list[str]:
        out = [f"{k}={v!r} must be a number >= 0" for k, v in dataclasses.asdict(self).items()
               if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0]
        if not out and (self.cpus <= 0 or self.train_cpus <= 0):
            out.append("cpus and train_cpus must be above 0 (a unit runs in a process)")
        return out


class Method:
    """Base of every method. A subclass sets `name`, `Config` (a dataclass whose fields all have
    defaults) and `capabilities`, and implements what they need: `policy` for POLICY, `world_model`
    for WORLD_MODEL, `fit` and `load` when `needs_training`. `class MyBase(Method, abstract=True)`
    makes a shared base that is not checked.

    Optional declarations:
    - `needs_images`: its policies read rgb/depth/xyz/mask; other methods' tasks skip rendering, which
      is most of a simulator's cost on CPU.
    - `privileged`: its policies receive `Episode.privileged` (see `uses_privileged`).
    - `version`: bumped when a change to a trained method's code changes what training makes; part of
      its units' ids, so checkpoints of older code are never reused.
    - `stand_in_for`: "X" when this method imitates a system X whose weights are not available here.
    - `paper_key`: the paper's method this one is compared with (`harness compare`), or None.
    - `resources`: a `Resources`, what one unit holds (default one CPU, no GPU).
    """

    name: ClassVar[str] = ""
    Config: ClassVar[type] = type(None)
    capabilities: ClassVar[frozenset[str]] = frozenset()
    needs_images: ClassVar[bool] = False
    needs_training: ClassVar[bool] = False
    privileged: ClassVar[bool] = False
    version: ClassVar[int] = 1
    stand_in_for: ClassVar[str | None] = None
    paper_key: ClassVar[str | None] = None
    resources: ClassVar[Resources] = Resources()

    def __init_subclass__(cls, abstract: bool = False, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not abstract:
            problems = _method_class_problems(cls)
            if problems:
                raise TypeError(f"method class {cls.__module__}.{cls.__qualname__} is incomplete:\n  - "
                                + "\n  - ".join(problems))

    def __init__(self, config: Any | None = None) -> None:
        self.config = config if config is not None else self.Config()

    # -- what the plan asks before any work starts -------------------------------------------
    @classmethod
    def unsupported_reason(cls, task: TaskInfo) -> str | None:
        """Why this method cannot run `task`, or None."""
        return None

    def config_problems(self) -> list[str]:
        """What this machine lacks for this config (weights, packages), each with its fix; [] if none."""
        return []

    def identity(self) -> dict:
        """What determines this method's results beyond its config's own fields (e.g. the training
        budget its size names); part of every unit id. {} by default."""
        return {}

    def uses_privileged(self) -> bool:
        """Whether this configured method's policies get `Episode.privileged` (default: `privileged`)."""
        return self.privileged

    def cost_hints(self, image_size: tuple[int, int]) -> dict[str, float]:
        """Work, for `harness plan` (harness/cost.py): {"train": FLOPs of one training unit, "train_steps": its
        optimiser steps, "eval": FLOPs of the network calls of one evaluation unit, "eval_calls": how many,
        "params": parameters saved}, estimated from the sizes the config states (about 6 x parameters x
        tokens a training sample, 2 x for inference). A timing measured at one config is split into a cost
        per call and its FLOPs, and rebuilt at another's; on a GPU the FLOPs are the time. {} (the
        default): timings are used as measured, and never moved to a GPU."""
        return {}

    # -- the capabilities --------------------------------------------------------------------
    def fit(self, request: TrainRequest) -> dict | None:
        """Train on `request.demos`, write the checkpoint into `request.out`; return timings or None."""
        raise NotImplementedError(f"method {self.name!r} does not train")

    def policy(self, task: TaskSpec, episode: Episode) -> Policy:
        """A fresh Policy for one episode."""
        raise NotImplementedError(f"method {self.name!r} has no policy capability")

    def world_model(self) -> WorldModel:
        raise NotImplementedError(f"method {self.name!r} has no world_model capability")

    def save(self, directory: Path) -> None:
        raise NotImplementedError(f"method {self.name!r} has nothing to save")

    def load(self, directory: Path) -> None:
        raise NotImplementedError(f"method {self.name!r} has nothing to load")


def _method_class_problems(cls: type) -> list[str]:
    out = []
    if not isinstance(cls.name, str) or not cls.name or cls.name != cls.name.strip():
        out.append("set `name`, the name suites use (e.g. name = \"my-policy\")")
    cfg = cls.Config
    if not (isinstance(cfg, type) and dataclasses.is_dataclass(cfg)):
        out.append("set `Config` to a dataclass (e.g. @dataclass(frozen=True) class MyConfig: ...)")
    else:
        bare = [f.name for f in dataclasses.fields(cfg) if f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING]
        if bare:
            out.append(f"give every field of {cfg.__name__} a default (suites overlay only what they set): {bare}")
    res = getattr(cls, "resources", None)
    if not isinstance(res, Resources):
        out.append(f"`resources` must be a harness.core.api.Resources, got {res!r}")
    else:
        out.extend(f"resources: {why}" for why in res.problems())
    caps = cls.capabilities
    if not isinstance(caps, frozenset) or not caps or not caps <= CAPABILITIES:
        out.append(f"set `capabilities` to a non-empty frozenset of {sorted(CAPABILITIES)}; got {caps!r}")
    else:
        needs = [(POLICY in caps, "policy", "capability 'policy'"),
                 (WORLD_MODEL in caps, "world_model", "capability 'world_model'"),
                 (cls.needs_training, "fit", "needs_training"), (cls.needs_training, "load", "needs_training")]
        for needed, member, why in needs:
            if needed and getattr(cls, member) is getattr(Method, member):
                out.append(f"implement `{member}` ({why} needs it)")
    return out
