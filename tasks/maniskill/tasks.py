"""The ManiSkill3 tasks of sim15 (Panda, CPU simulation, ManiSkill's motion-planning experts)."""

from __future__ import annotations

from tasks.maniskill.adapter import ManiSkillTask

MP = "tasks.experts.maniskill_motion_planning:MotionPlanningExpert"


class PickCube(ManiSkillTask):
    name = "maniskill/PickCube"
    env_id = "PickCube-v1"
    robot = "panda"
    instruction = "pick up the red cube and move it to the green goal"
    horizon = 100
    expert = MP
    # 2: the goal is drawn in the camera image (ManiSkill hides it from sensors); 3: every reset
    # rebuilds the scene; 4: ee_pose actions solved from the current scene's robot (ManiSkillTask.version)
    version = 4


class StackCube(ManiSkillTask):
    name = "maniskill/StackCube"
    env_id = "StackCube-v1"
    robot = "panda"
    instruction = "stack the red cube on the green cube"
    horizon = 150
    expert = MP


class PushCube(ManiSkillTask):
    name = "maniskill/PushCube"
    env_id = "PushCube-v1"
    robot = "panda"
    instruction = "push the cube to the goal region in front of it"
    horizon = 100
    expert = MP


class PullCube(ManiSkillTask):
    name = "maniskill/PullCube"
    env_id = "PullCube-v1"
    robot = "panda"
    instruction = "pull the cube back to the goal region behind it"
    horizon = 100
    expert = MP


class LiftPegUpright(ManiSkillTask):
    name = "maniskill/LiftPegUpright"
    env_id = "LiftPegUpright-v1"
    robot = "panda"
    instruction = "lift the peg lying on the table and stand it upright"
    horizon = 400  # the expert's plans run up to ~360 steps
    expert = MP


class PullCubeTool(ManiSkillTask):
    name = "maniskill/PullCubeTool"
    env_id = "PullCubeTool-v1"
    robot = "panda"
    instruction = "use the L-shaped tool to pull the cube closer"
    horizon = 450  # the expert's plans run up to ~410 steps
    expert = MP


class PlaceCubeOnTable(ManiSkillTask):
    """Unseen: PickCube's scene with the goal on the table (a new target)."""

    regimes = ("ood-task",)

    name = "maniskill/PlaceCubeOnTable"
    env_id = "PlaceCubeOnTable-v1"
    solution = "PickCube-v1"
    robot = "panda"
    # Only words the seen instructions use (PickCube's, Stack's "on", Lift's "table"): zero-shot is then
    # a new composition, not a new vocabulary (docs/protocol.md, "What zero-shot can mean here").
    instruction = "pick up the red cube and move it to the green goal on the table"
    horizon = 100
    expert = MP
    # 2: the goal is drawn in the camera image (ManiSkill hides it from sensors); 3: every reset
    # rebuilds the scene; 4: ee_pose actions solved from the current scene's robot (ManiSkillTask.version);
    # 5: the instruction in seen words only
    version = 5


class StackCubeSwap(ManiSkillTask):
    """Unseen: StackCube's scene, the green cube onto the red one (a new object to pick)."""

    regimes = ("ood-task",)

    name = "maniskill/StackCubeSwap"
    env_id = "StackCubeSwap-v1"
    solution = "StackCube-v1"
    robot = "panda"
    instruction = "stack the green cube on the red cube"
    horizon = 150
    expert = MP


# -- Pretraining-corpus tasks (harness/corpus.py): ManiSkill scenes sim15 does not use, recorded as
# RGB + XYZ video for the 4D backbone's pretraining only (the role of DROID and BridgeData V2). Never
# evaluated: each declares no regime but `id`, and sim15's task groups leave them out.
class PlaceSphere(ManiSkillTask):
    name = "maniskill/PlaceSphere"
    env_id = "PlaceSphere-v1"
    robot = "panda"
    instruction = "place the blue sphere into the bin"
    horizon = 150
    expert = MP


class StackPyramid(ManiSkillTask):
    name = "maniskill/StackPyramid"
    env_id = "StackPyramid-v1"
    robot = "panda"
    instruction = "stack the three cubes into a pyramid"
    horizon = 400
    expert = MP


class PegInsertionSide(ManiSkillTask):
    name = "maniskill/PegInsertionSide"
    env_id = "PegInsertionSide-v1"
    robot = "panda"
    instruction = "insert the peg into the hole in the box"
    horizon = 400
    expert = MP


class PlugCharger(ManiSkillTask):
    name = "maniskill/PlugCharger"
    env_id = "PlugCharger-v1"
    robot = "panda"
    instruction = "plug the charger into the socket"
    horizon = 400
    expert = MP
