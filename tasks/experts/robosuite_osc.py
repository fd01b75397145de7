"""Scripted pick expert for robosuite over privileged object poses, in OSC delta-pose control.

Closed loop, one control step per chunk: the script reacts to where the cube and the gripper are.
Phases: above the cube (yaw aligned with a cube face), descend, close, lift.
"""

from __future__ import annotations

import numpy as np

from harness.api import ActionChunk, Observation, TaskSpec

OPEN, CLOSE = -1.0, 1.0  # robosuite gripper command
POS_GAIN = 12.0  # delta action per metre of error (OSC scales 1.0 to 5 cm per step)
YAW_GAIN = 2.0


def _yaw(quat_xyzw: np.ndarray) -> float:
    """Heading of the frame's x axis in the world's horizontal plane (well defined for a
    downward-pointing gripper, unlike an Euler yaw)."""
    x, y, z, w = quat_xyzw
    return float(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z)))


def _wrap_quarter(angle: float) -> float:
    """A cube looks the same every 90 degrees: the smallest equivalent rotation."""
    return float((angle + np.pi / 4) % (np.pi / 2) - np.pi / 4)


class LiftExpert:
    def __init__(self, task_cls, spec: TaskSpec, seed: int, object_key: str = "cube",
                 lift_height: float = 0.12) -> None:
        self.spec = spec
        self.object_key = object_key
        self.lift_height = lift_height
        self.phase = "approach"
        self.count = 0

    def reset(self, obs: Observation) -> None:
        self.phase, self.count = "approach", 0
        self.start_z = float(obs.privileged[f"{self.object_key}_pos"][2])

    def episode_info(self) -> dict:
        return {"final_phase": self.phase}

    def act(self, obs: Observation) -> ActionChunk:
        p = obs.privileged
        eef, cube = p["robot0_eef_pos"], p[f"{self.object_key}_pos"]
        yaw_err = _wrap_quarter(_yaw(p[f"{self.object_key}_quat"]) - _yaw(p["robot0_eef_quat"]))
        grip, target = OPEN, cube.copy()
        if self.phase == "approach":
            target = cube + np.array([0.0, 0.0, 0.08])
            if np.linalg.norm(target - eef) < 0.01 and abs(yaw_err) < 0.05:
                self.phase = "descend"
        if self.phase == "descend":
            target = cube + np.array([0.0, 0.0, -0.005])
            if np.linalg.norm(target - eef) < 0.008:
                self.phase = "close"
        if self.phase == "close":
            grip, target = CLOSE, cube + np.array([0.0, 0.0, -0.005])
            self.count += 1
            if self.count >= 12:
                self.phase = "lift"
        if self.phase == "lift":
            grip = CLOSE
            target = np.array([eef[0], eef[1], self.start_z + self.lift_height])
        action = np.zeros(self.spec.action_dim, np.float32)
        action[:3] = np.clip(POS_GAIN * (target - eef), -1, 1)
        # Yaw only, about the world z axis.
        action[5] = np.clip(YAW_GAIN * yaw_err, -1, 1) if self.phase in ("approach", "descend") else 0.0
        action[-1] = grip
        return ActionChunk(action[None], self.spec.control, self.spec.control_dt)
