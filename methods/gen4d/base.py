"""What the trained 4D baselines share: PointAction's world-model training (the codec, the Wan
backbone, the corpus pretraining and the post-training, all through the parts cache), without its
decoder and segmenter. Each baseline changes one thing (methods/gen4d/*.py); a part it has in common
with PointAction (the corpus-pretrained backbone, the post-trained model) is built once for both."""

from __future__ import annotations

from dataclasses import dataclass

from harness.core.api import PAPER_FRAMES, STEPS_PER_CHUNK_STEP, WORLD_MODEL
from methods.pointaction.method import PointActionConfig, PointActionMethod


@dataclass(frozen=True)
class World4DConfig:
    model: str = "tiny"  # the size and budget of PointAction's world model (methods/pointaction/budgets.py)
    demos: int = 8  # demos per task (the suite profile's `demos`)
    post_train_steps: int = 0  # steps on the training set after corpus pretraining (the suite's)
    frames: int = PAPER_FRAMES
    stride: int = STEPS_PER_CHUNK_STEP
    # as PointActionConfig: the paper's input (the first image alone) and clips from several cameras
    first_xyz: str = "generated"
    geometry: str = "any-camera"
    text_encoder: str = "hashed"


class World4DBase(PointActionMethod, abstract=True):
    """A PointAction world model as a method of its own: `Config` holds only what a world model needs."""

    Config = World4DConfig
    capabilities = frozenset({WORLD_MODEL})
    world_only = True
    paper_key = None
    variant_name = "xyz-robot"  # PointAction's variant whose parts it trains (xyz-robot-da3: the depth net too)

    def __init__(self, config: World4DConfig | None = None) -> None:
        own = config if config is not None else self.Config()
        super().__init__(self.pointaction_config(own))
        self.own_config = own

    def pointaction_config(self, c: World4DConfig) -> PointActionConfig:
        return PointActionConfig(model=c.model, variant=self.variant_name, demos=c.demos, frames=c.frames,
                                 stride=c.stride, text_encoder=c.text_encoder, post_train_steps=c.post_train_steps,
                                 first_xyz=c.first_xyz, geometry=c.geometry)
