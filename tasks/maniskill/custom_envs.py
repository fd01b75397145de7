"""ManiSkill environments for unseen-task variants: the seen scenes with a goal training never shows.
Registered with ManiSkill on import; each reuses its base task's motion-planning solution."""

from __future__ import annotations

from mani_skill.envs.tasks.tabletop.pick_cube import PickCubeEnv
from mani_skill.envs.tasks.tabletop.stack_cube import StackCubeEnv
from mani_skill.utils.registration import register_env


@register_env("PlaceCubeOnTable-v1", max_episode_steps=50)
class PlaceCubeOnTableEnv(PickCubeEnv):
    """PickCube's scene; the goal lies on the table instead of in the air (a new target)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.max_goal_height = 0.0


@register_env("StackCubeSwap-v1", max_episode_steps=50)
class StackCubeSwapEnv(StackCubeEnv):
    """StackCube's scene with the roles reversed: the green cube goes onto the red one."""

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        # evaluate() and the motion-planning solution both read cubeA (moved) and cubeB (base).
        self.cubeA, self.cubeB = self.cubeB, self.cubeA
