"""`generic-4d`: the joint RGB-XYZ model pretrained on the corpus and never post-trained on the robot
split: a generic 4D generator in 4DNeX's role (stand-in). Its part is PointAction's corpus-pretrained
backbone itself, so it costs no training beyond PointAction's."""

from __future__ import annotations

from dataclasses import dataclass, replace

from methods.gen4d.base import World4DBase, World4DConfig
from methods.pointaction.method import PointActionConfig


@dataclass(frozen=True)
class Generic4DConfig:
    model: str = "tiny"
    demos: int = 8
    frames: int = World4DConfig.frames
    stride: int = World4DConfig.stride
    first_xyz: str = "generated"
    geometry: str = "any-camera"
    text_encoder: str = "hashed"


class Generic4DMethod(World4DBase):
    name = "generic-4d"
    Config = Generic4DConfig
    stand_in_for = "4DNeX"

    def pointaction_config(self, c) -> PointActionConfig:
        # No post_train_steps field: the suite's cannot reach it; 0 uses the pretrained part as it is.
        return replace(super().pointaction_config(World4DConfig(**vars(c))), post_train_steps=0)
