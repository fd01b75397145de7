"""One action convention across simulators for 49-step chunks.

An `ee_pose` action is an end-effector target in the world frame plus the gripper:
    [x, y, z, rx, ry, rz, gripper]   position in metres, rotation as an axis-angle vector,
                                     gripper -1 = open, +1 = closed
and each chunk step is held for `steps_per_chunk_step` control steps (2 by default: 49 chunk steps
cover 98 control steps, about 5 s at 20 Hz). Each simulator's own controller executes it:
  - ManiSkill (pd_joint_pos): inverse kinematics of the target (SAPIEN's Pinocchio model, from the
    current joint positions) -> joint-position targets;
  - robosuite (OSC delta pose): the pose error scaled to OSC's delta ranges (5 cm, 0.5 rad per step).
`expert_ee_chunk` turns an expert episode into this convention, so recorded demos from both
simulators share one action space.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from harness.api import Observation, TaskSpec
from tasks.base import StepResult, Task

EE_CONTROL = "ee_pose"
STEPS_PER_CHUNK_STEP = 2
OSC_POS_SCALE, OSC_ROT_SCALE = 0.05, 0.5  # robosuite's default OSC output limits per step


def _quat_wxyz_to_rot(q) -> Rotation:
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


class ManiSkillEE:
    """ee_pose <-> pd_joint_pos for a ManiSkill Panda."""

    def __init__(self, task) -> None:
        self.env = task.env.unwrapped
        art = self.robot._objs[0]
        # Kinematics only (the same robot description in every scene), so one model serves them all.
        self.model = art.create_pinocchio_model()
        names = [link.name for link in art.links]
        self.tcp = next(i for i, n in enumerate(names) if n.endswith("hand_tcp"))
        self.arm = 7
        self.mask = np.array([1] * self.arm + [0] * (art.dof - self.arm), dtype=np.int32)  # IK moves the arm only

    @property
    def robot(self):
        # Read at each call: every reset builds a new scene with a new robot, and IK must start from
        # the joints of the robot being driven, not from where an earlier scene's robot was left.
        return self.env.agent.robot

    def _base(self):
        import sapien

        p = self.robot.pose
        return sapien.Pose(p.p[0].cpu().numpy(), p.q[0].cpu().numpy())

    def native(self, a: np.ndarray, obs: Observation) -> np.ndarray:
        import sapien

        target = sapien.Pose(a[:3], Rotation.from_rotvec(a[3:6]).as_quat()[[3, 0, 1, 2]])
        local = self._base().inv() * target
        q0 = self.robot.get_qpos()[0].cpu().numpy()
        q, _, _ = self.model.compute_inverse_kinematics(self.tcp, local, initial_qpos=q0, active_qmask=self.mask,
                                                        eps=1e-5, max_iterations=100)
        return np.r_[q[:self.arm], -a[6]].astype(np.float32)  # ManiSkill's gripper: +1 open, -1 closed

    def from_native(self, native: np.ndarray, obs_after: Observation) -> np.ndarray:
        """The ee_pose whose execution is this joint target (forward kinematics of the target)."""
        q = self.robot.get_qpos()[0].cpu().numpy().copy()
        q[:self.arm] = native[:self.arm]
        self.model.compute_forward_kinematics(q)
        world = self._base() * self.model.get_link_pose(self.tcp)
        return np.r_[world.p, _quat_wxyz_to_rot(world.q).as_rotvec(), -native[-1]].astype(np.float32)


class RobosuiteEE:
    """ee_pose <-> OSC delta pose for robosuite arms."""

    def __init__(self, task) -> None:
        pass

    def native(self, a: np.ndarray, obs: Observation) -> np.ndarray:
        p = obs.privileged
        eef, q = p["robot0_eef_pos"], p["robot0_eef_quat"]  # quaternion as x, y, z, w
        dpos = np.clip((a[:3] - eef) / OSC_POS_SCALE, -1, 1)
        err = (Rotation.from_rotvec(a[3:6]) * Rotation.from_quat(q).inv()).as_rotvec()
        drot = np.clip(err / OSC_ROT_SCALE, -1, 1)
        return np.r_[dpos, drot, a[6]].astype(np.float32)

    def from_native(self, native: np.ndarray, obs_after: Observation) -> np.ndarray:
        """The pose the arm reached under this command (OSC tracks within a step or two)."""
        p = obs_after.privileged
        return np.r_[p["robot0_eef_pos"], Rotation.from_quat(p["robot0_eef_quat"]).as_rotvec(),
                     native[-1]].astype(np.float32)


def ee_converter(task):
    """The ee_pose <-> native-action converter of a task's simulator."""
    return {"maniskill": ManiSkillEE, "robosuite": RobosuiteEE}[task.simulator](task)


@dataclass(frozen=True)
class EEOptions:
    steps_per_chunk_step: int = STEPS_PER_CHUNK_STEP


class EEPoseTask:
    """A task seen through the ee_pose convention: one step = one chunk step = K control steps."""

    def __init__(self, inner: Task, options: EEOptions = EEOptions()) -> None:
        self.inner, self.k = inner, options.steps_per_chunk_step
        self.conv = ee_converter(inner)
        s = inner.spec
        inf = np.full(7, np.inf, np.float32)
        self.spec = TaskSpec(name=s.name, simulator=s.simulator, robot=s.robot, instruction=s.instruction,
                             horizon=math.ceil(s.horizon / self.k), control=EE_CONTROL, action_dim=7,
                             action_low=-inf, action_high=inf, control_dt=s.control_dt * self.k,
                             proprio_dim=s.proprio_dim, image_size=s.image_size)
        self._obs: Observation | None = None

    def reset(self, seed: int) -> Observation:
        self._obs = self.inner.reset(seed)
        return self._obs

    def step(self, action: np.ndarray, observe: bool = True) -> StepResult:
        a = np.asarray(action, np.float32).reshape(-1)
        result = None
        for i in range(self.k):
            result = self.inner.step(self.conv.native(a, self._obs), observe=observe and i == self.k - 1)
            self._obs = result.obs
            if result.success:
                break
        return result


def expert_ee_chunk(inner: Task, seed: int, k: int = STEPS_PER_CHUNK_STEP) -> tuple[np.ndarray, bool]:
    """Run the task's expert in its native control and express the episode as an ee_pose chunk
    (one row per chunk step: the target of every k-th control step). Returns (chunk, success)."""
    from tasks.chunks import ExpertRun

    conv = ee_converter(inner)
    run = ExpertRun(inner, seed)
    targets = [conv.from_native(native, r.obs) for _, native, r in run]
    success = run.success
    rows = targets[k - 1::k]
    if len(targets) % k:
        rows.append(targets[-1])
    return np.stack(rows), success


def replay_chunk(player: EEPoseTask, seed: int, chunk: np.ndarray, hold: int = 10) -> bool:
    """Execute a chunk open loop from `seed`, then hold its last target for `hold` chunk steps (a
    chunk's end is a pose to stay at, as a robot does when its plan runs out). Returns success."""
    player.reset(seed)
    rows = list(chunk) + [chunk[-1]] * hold
    return any(player.step(row).success for row in rows[:player.spec.horizon])
