"""The robosuite tasks of sim15 (Panda by default; other arms through `robot_variant`)."""

from __future__ import annotations

import numpy as np

from tasks.robosuite.adapter import RobosuiteTask

PICK = "tasks.experts.robosuite_osc:ScriptedPickPlace"


class Lift(RobosuiteTask):
    name = "robosuite/Lift"
    env_name = "Lift"
    robot = "panda"
    instruction = "lift the red cube off the table"
    horizon = 150
    expert = PICK
    expert_args = {"obj": "cube"}


class Stack(RobosuiteTask):
    name = "robosuite/Stack"
    env_name = "Stack"
    robot = "panda"
    instruction = "stack the red cube on the green cube"
    horizon = 200
    expert = PICK
    # cubeA (red, half size 0.02) onto cubeB (green, half size 0.025): release 5 mm above contact.
    expert_args = {"obj": "cubeA", "onto": "cubeB", "place_dz": 0.025 + 0.02 + 0.008}


class StackSwap(Stack):
    """Unseen: the Stack scene with the roles reversed (a new object to pick)."""

    regimes = ("ood-task",)

    name = "robosuite/StackSwap"
    instruction = "stack the green cube on the red cube"
    expert_args = {"obj": "cubeB", "onto": "cubeA", "place_dz": 0.02 + 0.025 + 0.008}

    def success(self) -> bool:
        env = self.env
        table_z = env.model.mujoco_arena.table_offset[2]
        lifted = env.sim.data.body_xpos[env.cubeB_body_id][2] > table_z + 0.04
        grasping = env._check_grasp(gripper=env.robots[0].gripper, object_geoms=env.cubeB)
        return bool(lifted and not grasping and env.check_contact(env.cubeA, env.cubeB))


class _PickPlace(RobosuiteTask):
    env_name = "PickPlace"
    robot = "panda"
    horizon = 250
    expert = PICK
    object_type: str

    def privileged_extra(self) -> dict:
        env = self.env
        return {"target_pos": np.array(env.target_bin_placements[env.object_to_id[self.object_type]])}


class PickPlaceCan(_PickPlace):
    name = "robosuite/PickPlaceCan"
    object_type = "can"
    env_kwargs = {"single_object_mode": 2, "object_type": "can"}
    instruction = "put the can in its bin"
    expert_args = {"obj": "Can", "to": "target_pos", "place_dz": 0.12}


class PickPlaceMilk(_PickPlace):
    name = "robosuite/PickPlaceMilk"
    object_type = "milk"
    env_kwargs = {"single_object_mode": 2, "object_type": "milk"}
    instruction = "put the milk carton in its bin"
    expert_args = {"obj": "Milk", "to": "target_pos", "place_dz": 0.14}


class PickPlaceBread(_PickPlace):
    """Seen: the bin scene with the bread (the can's scene, another object)."""

    name = "robosuite/PickPlaceBread"
    object_type = "bread"
    env_kwargs = {"single_object_mode": 2, "object_type": "bread"}
    instruction = "put the bread in its bin"
    expert_args = {"obj": "Bread", "to": "target_pos", "place_dz": 0.12}


class PickPlaceCanOtherBin(PickPlaceCan):
    """Unseen: the can's scene, but into the bread's bin (a new target). Its instruction composes two seen
    ones ("put the can in its bin", "put the bread in its bin"): no word of it is new."""

    regimes = ("ood-task",)

    name = "robosuite/PickPlaceCanOtherBin"
    instruction = "put the can in the bread bin"
    # 3 (over the adapter's 2): into the bread's bin (was the diagonal one, "...across from its usual one")
    version = 3
    target_object = "bread"

    def _target_bin(self) -> int:
        return self.env.object_to_id[self.target_object]

    def privileged_extra(self) -> dict:
        return {"target_pos": np.array(self.env.target_bin_placements[self._target_bin()])}

    def success(self) -> bool:
        env = self.env
        pos = env.sim.data.body_xpos[env.obj_body_id[self.object_type.capitalize()]]
        return not env.not_in_bin(pos, self._target_bin())


class LiftBread(PickPlaceBread):
    """Unseen: the bread's bin scene with another goal: lift it 10 cm instead of moving it."""

    regimes = ("ood-task",)

    name = "robosuite/LiftBread"
    instruction = "lift the bread up"  # seen words only (was "...out of the bin")
    version = 3  # over the adapter's 2: the instruction
    expert_args = {"obj": "Bread", "lift_height": 0.14}
    horizon = 150

    def reset(self, seed):
        obs = super().reset(seed)
        self._start_z = float(obs.privileged["Bread_pos"][2])
        return obs

    def privileged_extra(self) -> dict:
        return {}

    def success(self) -> bool:
        env = self.env
        z = env.sim.data.body_xpos[env.obj_body_id[self.object_type.capitalize()]][2]
        return bool(z > self._start_z + 0.1)


def with_robot(base: type, robosuite_robot: str, key: str) -> type:
    """The same task on another arm: `robosuite/Lift@xarm7` runs Lift with robosuite's XArm7."""
    return type(base.__name__ + robosuite_robot, (base,), {
        "name": f"{base.name}@{key}", "robot": key, "robosuite_robot": robosuite_robot,
        "horizon": int(base.horizon * 1.5),  # other arms track OSC targets more slowly than the Panda
        "__doc__": f"{base.name} on robosuite's {robosuite_robot}.", "__module__": __name__})


# Embodiments beyond the Panda: Sawyer as the second pretraining arm; XArm7 (the paper's xArm7) and
# Kinova3 (in the YAM role) as arms unseen in pretraining. Three tasks each, same scripted expert.
# (The bin tasks are out of the Sawyer's comfortable reach in this scene: its expert fails them.)
EMBODIMENT_ROBOTS = {"sawyer": "Sawyer", "xarm7": "XArm7", "kinova3": "Kinova3"}
# PickPlaceMilk on the Sawyer: a pretraining-corpus task (harness/corpora/sim-pretrain.yaml), kept as video
# whether or not its expert reaches the bin.
EMBODIMENT_TASKS = {"sawyer": (Lift, Stack, StackSwap, PickPlaceMilk), "xarm7": (Lift, Stack, PickPlaceBread),
                    "kinova3": (Lift, Stack, PickPlaceBread)}
for _key, _rs in EMBODIMENT_ROBOTS.items():
    for _base in EMBODIMENT_TASKS[_key]:
        _cls = with_robot(_base, _rs, _key)
        globals()[_cls.__name__] = _cls
