"""Scripted experts for robosuite over privileged object poses, in OSC delta-pose control.

Closed loop, one control step per chunk: the script reacts to where the object and the gripper are.
Pick-and-place phases: above the object (yaw aligned with a face), descend, close, lift, carry over
the target, lower, open, retreat. Without a target the episode ends after the lift (Lift).
"""

from __future__ import annotations

import numpy as np

from harness.core.api import ActionChunk, Observation, Policy, TaskSpec

OPEN, CLOSE = -1.0, 1.0  # robosuite gripper command
POS_GAIN = 12.0  # delta action per metre of error (OSC maps 1.0 to 5 cm per step)
YAW_GAIN = 2.0


def _yaw(quat_xyzw: np.ndarray) -> float:
    """Heading of the frame's x axis in the world's horizontal plane (well defined for a
    downward-pointing gripper, unlike an Euler yaw)."""
    x, y, z, w = quat_xyzw
    return float(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z)))


def _wrap_quarter(angle: float) -> float:
    """A box looks the same every 90 degrees: the smallest equivalent rotation."""
    return float((angle + np.pi / 4) % (np.pi / 2) - np.pi / 4)


class ScriptedPickPlace(Policy):
    def __init__(self, task_cls, spec: TaskSpec, seed: int, obj: str = "cube", onto: str | None = None,
                 to: str | None = None, place_dz: float = 0.05, lift_height: float = 0.12,
                 grasp_dz: float = -0.005) -> None:
        self.spec = spec
        self.obj, self.onto, self.to = obj, onto, to
        self.place_dz, self.lift_height, self.grasp_dz = place_dz, lift_height, grasp_dz
        self.phase, self.count = "approach", 0

    def reset(self, obs: Observation) -> None:
        self.phase, self.count = "approach", 0
        self.start_z = float(obs.privileged[f"{self.obj}_pos"][2])

    def episode_info(self) -> dict:
        return {"final_phase": self.phase}

    def _target(self, p) -> np.ndarray | None:
        if self.onto:
            return p[f"{self.onto}_pos"] + np.array([0.0, 0.0, self.place_dz])
        if self.to:
            return p[self.to] + np.array([0.0, 0.0, self.place_dz])
        return None

    def _next(self, phase: str) -> None:
        self.phase, self.count = phase, 0

    def act(self, obs: Observation) -> ActionChunk:
        p = obs.privileged
        eef, obj = p["robot0_eef_pos"], p[f"{self.obj}_pos"]
        place = self._target(p)
        yaw_err = _wrap_quarter(_yaw(p[f"{self.obj}_quat"]) - _yaw(p["robot0_eef_quat"]))
        grip, target, align = OPEN, eef.copy(), False
        self.count += 1
        if self.phase == "approach":
            target, align = obj + np.array([0.0, 0.0, 0.08]), True
            if np.linalg.norm(target - eef) < 0.01 and (abs(yaw_err) < 0.05 or self.count > 80):
                self._next("descend")
        if self.phase == "descend":
            target, align = obj + np.array([0.0, 0.0, self.grasp_dz]), True
            if np.linalg.norm(target - eef) < 0.008 or self.count > 60:
                self._next("close")
        if self.phase == "close":
            grip, target = CLOSE, obj + np.array([0.0, 0.0, self.grasp_dz])
            if self.count >= 12:
                self._next("lift")
        if self.phase == "lift":
            grip = CLOSE
            carry_z = self.start_z + self.lift_height if place is None else max(place[2] + 0.08, self.start_z + 0.1)
            target = np.array([eef[0], eef[1], carry_z])
            if place is not None and abs(eef[2] - carry_z) < 0.01:
                self._next("carry")
        if self.phase == "carry":
            grip = CLOSE
            target = np.array([place[0], place[1], max(place[2] + 0.08, self.start_z + 0.1)])
            if np.linalg.norm(target[:2] - eef[:2]) < 0.01:
                self._next("lower")
        if self.phase == "lower":
            grip, target = CLOSE, place
            if np.linalg.norm(target - eef) < 0.008 or self.count > 40:
                self._next("release")
        if self.phase == "release":
            grip, target = OPEN, place
            if self.count >= 10:
                self._next("retreat")
        if self.phase == "retreat":
            target = np.array([eef[0], eef[1], place[2] + 0.1])
        action = np.zeros(self.spec.action_dim, np.float32)
        action[:3] = np.clip(POS_GAIN * (target - eef), -1, 1)
        action[5] = np.clip(YAW_GAIN * yaw_err, -1, 1) if align else 0.0  # yaw about the world z axis
        action[-1] = grip
        return ActionChunk(action[None], self.spec.control, self.spec.control_dt)


class DoorExpert(Policy):
    """Grasp the lever handle from above, then pull it along the door's arc about the hinge."""

    def __init__(self, task_cls, spec: TaskSpec, seed: int, grasp_dx: float = 0.03) -> None:
        self.spec = spec
        self.grasp_dx = grasp_dx
        self.phase, self.count = "approach", 0

    def reset(self, obs: Observation) -> None:
        self.phase, self.count = "approach", 0

    def episode_info(self) -> dict:
        return {"final_phase": self.phase}

    def act(self, obs: Observation) -> ActionChunk:
        p = obs.privileged
        eef, handle, hinge = p["robot0_eef_pos"], p["handle_pos"], p["hinge_pos"]
        grasp = handle + np.array([self.grasp_dx, 0.0, 0.0])
        grip, target = OPEN, eef.copy()
        self.count += 1
        if self.phase == "approach":
            target = grasp + np.array([0.0, 0.0, 0.07])
            if np.linalg.norm(target - eef) < 0.01:
                self.phase, self.count = "descend", 0
        if self.phase == "descend":
            target = grasp.copy()
            if np.linalg.norm(target - eef) < 0.008 or self.count > 40:
                self.phase, self.count = "close", 0
        if self.phase == "close":
            grip, target = CLOSE, grasp
            if self.count >= 12:
                self.phase, self.count = "pull", 0
        if self.phase == "pull":
            grip = CLOSE
            radial = (eef - hinge)[:2]
            tangent = np.array([-radial[1], radial[0]])
            if tangent[1] < 0:  # the door swings towards the robot (+y)
                tangent = -tangent
            tangent /= np.linalg.norm(tangent) + 1e-9
            target = eef + np.r_[tangent * 0.05, 0.0]
        action = np.zeros(self.spec.action_dim, np.float32)
        action[:3] = np.clip(POS_GAIN * (target - eef), -1, 1)
        action[-1] = grip
        return ActionChunk(action[None], self.spec.control, self.spec.control_dt)
