"""`rgbd-joint`: RGB and geometry as extra channels of one video model rather than side by side: the
role of TesserAct's RGB-D(N) video model (stand-in). Like TesserAct it is given the first frame's
geometry with its RGB (first_xyz "given"); the geometry is coded as PointAction codes it (XYZ change from
the first frame), so the two differ in how the modalities are joined (WorldModelConfig.layout) and in
training: every weight trained at once on the corpus, then post-trained on the split, no RGB stage."""

from __future__ import annotations

from dataclasses import dataclass, replace

from methods.gen4d.base import World4DBase, World4DConfig
from methods.pointaction.world_model import WorldModelConfig


@dataclass(frozen=True)
class RGBDJointConfig(World4DConfig):
    first_xyz: str = "given"  # TesserAct's input: the first RGB-D(N) frame

    def __post_init__(self) -> None:
        if self.first_xyz != "given":
            raise ValueError(f"rgbd-joint first_xyz {self.first_xyz!r}: one token holds RGB and geometry, so the "
                             "first frame's geometry must be given with its RGB ('given')")


class RGBDJointMethod(World4DBase):
    name = "rgbd-joint"
    Config = RGBDJointConfig
    stand_in_for = "TesserAct"

    def world_spec(self, world: WorldModelConfig) -> WorldModelConfig:
        return replace(world, layout="channels")
