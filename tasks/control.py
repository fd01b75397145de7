"""One action convention across simulators for 49-step chunks.

An `ee_pose` action is an end-effector target in the world frame plus the gripper:
    [x, y, z, rx, ry, rz, gripper]   position in metres, rotation as an axis-angle vector,
                                     gripper -1 = open, +1 = closed
and each chunk step is held for STEPS_PER_CHUNK_STEP control steps (2: 49 chunk steps cover 98
control steps, about 5 s at 20 Hz); the constants are the contract's (harness/core/api.py). Each
simulator's own controller executes it (the episode loop, tasks/rollout.py, calls the converter):
  - ManiSkill (pd_joint_pos): inverse kinematics of the target (SAPIEN's Pinocchio model, from the
    current joint positions) -> joint-position targets;
  - robosuite (OSC delta pose): the pose error scaled to OSC's delta ranges (5 cm, 0.5 rad per step).
`expert_ee_chunk` turns an expert episode into this convention, so recorded demos from both
simulators share one action space; `replay_chunk` executes such a chunk open loop.
"""

from __future__ import annotations

import weakref

import numpy as np
from scipy.spatial.transform import Rotation

from harness.core.api import EE_CONTROL, STEPS_PER_CHUNK_STEP, ActionChunk, Observation, Policy
from tasks.base import Task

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

    @staticmethod
    def position(obs: Observation) -> np.ndarray:
        """Where the end effector (the TCP) is, world frame."""
        return np.asarray(obs.privileged["tcp_pose"][:3], np.float32)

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

    @staticmethod
    def position(obs: Observation) -> np.ndarray:
        """Where the end effector is, world frame."""
        return np.asarray(obs.privileged["robot0_eef_pos"], np.float32)

    def from_native(self, native: np.ndarray, obs_after: Observation) -> np.ndarray:
        """The pose the arm reached under this command (OSC tracks within a step or two)."""
        p = obs_after.privileged
        return np.r_[p["robot0_eef_pos"], Rotation.from_quat(p["robot0_eef_quat"]).as_rotvec(),
                     native[-1]].astype(np.float32)


# One converter per simulator instance, made on first use (ManiSkill's builds a kinematic model).
_CONVERTERS: "weakref.WeakKeyDictionary[Task, object]" = weakref.WeakKeyDictionary()


def ee_converter(task: Task):
    """The ee_pose <-> native-action converter of a task's simulator."""
    if task not in _CONVERTERS:
        _CONVERTERS[task] = {"maniskill": ManiSkillEE, "robosuite": RobosuiteEE}[task.simulator](task)
    return _CONVERTERS[task]


def expert_ee_chunk(task: Task, seed: int, k: int = STEPS_PER_CHUNK_STEP) -> tuple[np.ndarray, bool]:
    """Run the task's expert in its native control and express the episode as an ee_pose chunk
    (one row per chunk step: the target of every k-th control step). Returns (chunk, success)."""
    from tasks.chunks import expert_rollout

    conv = ee_converter(task)
    run = expert_rollout(task, seed)
    targets = [conv.from_native(s.action, s.result.obs) for s in run]
    rows = targets[k - 1::k]
    if len(targets) % k:
        rows.append(targets[-1])
    return np.stack(rows), run.success


class ReplayPolicy(Policy):
    """An ee_pose chunk executed open loop, then its last target held (a chunk's end is a pose to stay
    at, as a robot does when its plan runs out)."""

    def __init__(self, chunk: np.ndarray, dt: float, hold: int = 10) -> None:
        self.chunk, self.dt, self.hold, self.done = np.asarray(chunk, np.float32), dt, hold, False

    def act(self, obs: Observation) -> ActionChunk:
        rows = np.repeat(self.chunk[-1:], self.hold, 0) if self.done else self.chunk
        self.done = True
        return ActionChunk(rows, EE_CONTROL, self.dt)


def replay_chunk(task: Task, seed: int, chunk: np.ndarray, hold: int = 10,
                 k: int = STEPS_PER_CHUNK_STEP) -> bool:
    """Execute an ee_pose chunk open loop from `seed` (each row k control steps), holding its last
    target until the horizon. Returns success."""
    from tasks.rollout import Rollout

    dt = task.spec.control_dt * k
    return Rollout(task, lambda: ReplayPolicy(chunk, dt, hold), seed).run().success
