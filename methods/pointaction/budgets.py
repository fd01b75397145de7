"""PointAction's parts and their training at each size (`PointActionConfig.model`): one typed Budget per
size, made of the parts' own config classes. Why each value is what it is: docs/pointaction.md §4.

The budget a config names is part of its units' ids (`PointActionMethod.identity`), so changing a
budget makes new units and new parts: results logged with another budget are never resumed into, and
parts trained on it never reused, whether or not `PointActionMethod.version` was bumped.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from harness.core.identity import config_dict, short_hash
from methods.common.low_precision import resolve_precision
from methods.pointaction.decoder import DecoderConfig
from methods.pointaction.depth_net import DepthNetConfig
from methods.pointaction.segmenter import SegmenterConfig
from methods.pointaction.world_model import WorldModelConfig


@dataclass(frozen=True)
class Budget:
    decoder: DecoderConfig  # its inputs, chunk and dimensions are set per variant and task at fit
    decoder_steps: int
    decoder_batch: int
    world: WorldModelConfig  # its training steps are its own fields (codec_steps, rgb_steps, joint_steps)
    segmenter: SegmenterConfig
    segmenter_steps: int
    depth: DepthNetConfig
    depth_steps: int
    # Training precision of the decoder's, the codec's and the DiT's products: "float32", "bfloat16", or
    # "auto" (bfloat16 only where the CPU has oneDNN's bfloat16 kernels; methods/common/low_precision.py).
    precision: str = "float32"
    # > 0: the decoder trains on windows of each demo starting up to this many chunk steps in.
    decoder_shifts: int = 0

    def for_this_machine(self) -> "Budget":
        """The budget with "auto" resolved for this CPU: what is trained, and what parts are keyed by."""
        p = resolve_precision(self.precision, "precision")
        return dataclasses.replace(
            self, precision=p, decoder=dataclasses.replace(self.decoder, train_dtype=p),
            world=dataclasses.replace(self.world, codec_train_dtype=p, dit_train_dtype=p))

    def as_dict(self) -> dict:
        """Plain values, each part through config_dict (fields added at their defaults left out)."""
        return {f.name: config_dict(v) if dataclasses.is_dataclass(v) else v
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}

    def fingerprint(self) -> str:
        return short_hash(self.as_dict())


BUDGETS = {
    # CI and tests: minutes on 2 cores. The decoder's point MLP (32, 64, 128) and RGB CNN (8 wide) are
    # narrow: the defaults were most of a step; 600 steps so the oracle row succeeds at ci size (§4.1).
    "tiny": Budget(
        decoder=DecoderConfig(model="tiny", n_points=64, hidden=64, depth=2, heads=2, point_feature=32,
                              point_widths=(32, 64, 128), frame_width=8, lr=1e-3),
        decoder_steps=600, decoder_batch=8,
        world=WorldModelConfig(model="tiny", codec_channels=16, latent_channels=16, codec_steps=60, rgb_steps=40,
                               joint_steps=40, lora_rank=8, sample_steps=8, batch=4, lr=1e-3, spatial_factor=8),
        segmenter=SegmenterConfig(model="tiny", width=8, levels=2), segmenter_steps=80,
        depth=DepthNetConfig(model="tiny", width=8, levels=2), depth_steps=80),
    # The ablation's small profile (3 tasks x 7 variants, 80 demos a task) on a laptop CPU.
    "small": Budget(
        decoder=DecoderConfig(model="small", n_points=128, hidden=128, depth=4, heads=4, point_feature=64,
                              point_widths=(32, 64, 128), frame_width=16, lr=1e-3, noise_draws=2),
        decoder_steps=2400, decoder_batch=8,
        world=WorldModelConfig(model="small", codec_channels=32, latent_channels=16, codec_steps=600,
                               rgb_steps=1600, joint_steps=1600, lora_rank=32, sample_steps=16, batch=4, lr=1e-3,
                               spatial_factor=8, cfg_scale=1.0, codec_loss="l1", background_snap=0.3,
                               colour_snap=0.15, xyz_coding="log-depth", xyz_reference="scene",
                               latent_stats="position", dit_prediction="sample", dit="tiny"),
        segmenter=SegmenterConfig(model="small", width=16, levels=3), segmenter_steps=200,
        depth=DepthNetConfig(model="small", width=16, levels=3), depth_steps=200,
        precision="auto"),
    # The paper's sizes (LoRA rank 128, 40 UniPC steps, CFG 2.5, 512 points): a GPU cluster's job.
    "paper": Budget(
        decoder=DecoderConfig(model="paper", n_points=512, hidden=256, depth=6, heads=4, point_feature=64),
        decoder_steps=100_000, decoder_batch=128,
        world=WorldModelConfig(model="paper", codec_channels=64, latent_channels=16, codec_steps=20000,
                               rgb_steps=20000, joint_steps=20000, lora_rank=128, sample_steps=40, batch=8, lr=1e-4,
                               spatial_factor=8),
        segmenter=SegmenterConfig(model="paper", width=32, levels=4), segmenter_steps=20_000,
        depth=DepthNetConfig(model="paper", width=32, levels=4), depth_steps=20_000),
}

# Budgets whose results were logged before a budget entered unit ids: at these fingerprints a unit's id
# leaves the budget out, so it is what it was (the committed small ablation, results/ablation-small, is
# planned to the same ids: tests/test_pretrained.py). Any other budget is in the id.
LOGGED_BEFORE_IDS_HAD_BUDGETS = {"small": "f9f72c5401882883"}
