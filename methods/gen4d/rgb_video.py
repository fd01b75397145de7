"""`rgb-video`: an RGB-only video model, no geometry: the role of LVP and Wan 2.1 (stand-in). It is
PointAction's world model without its XYZ half: the same codec and Wan backbone, pretrained on the
corpus's RGB by stage 1 alone (no joint stage), then post-trained on the training set's RGB with the
same objective, and sampled RGB-only through the plain backbone (video_model.sample_rgb). Its
rollouts have no XYZ, so every depth and geometry column of its rows is missing."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from harness.core.api import Observation, Rollout4D, WorldModel
from methods.common.video_model import rgb_flow_matching_loss, sample_rgb
from methods.gen4d.base import World4DBase
from methods.pointaction.world_model import PointWorldModel, WorldModelConfig, _batches, _fmt, _train
from methods.pointaction.world_geometry import rgb_to_unit, to_video


def post_train_rgb(wm: PointWorldModel, rgb: np.ndarray, instructions: list[str], steps: int, seed: int,
                   log=print) -> dict:
    """Stage 1's objective (RGB latents through the plain backbone) on another training set for `steps`;
    the codec and latent statistics stay as pretraining fitted them."""
    cfg, dev = wm.cfg, wm.device
    gen = torch.Generator().manual_seed(seed + 1)
    torch.manual_seed(seed + 1)
    z_rgb, _ = wm.encode(rgb, np.zeros(rgb.shape, np.float32))  # XYZ is not read by stage 1; zeros code fine
    text = wm.text.encode(list(instructions)).to(dev)
    null = wm.text.null(len(instructions)).to(dev)
    backbone = wm.dit.transformer
    params = [p for n, p in backbone.named_parameters() if "lora_" not in n and not n.endswith(".modality")]
    for p in params:
        p.requires_grad_(True)
    backbone.train()
    t0 = time.perf_counter()
    losses = _train(params, cfg.lr, steps, _batches(len(z_rgb), text, null, cfg, gen, dev), cfg.lr_schedule,
                    lambda idx, txt: rgb_flow_matching_loss(backbone, z_rgb[idx], txt, gen,
                                                            prediction=cfg.dit_prediction,
                                                            p_single_history=cfg.single_history))
    backbone.eval()
    log(f"  post-training (RGB only, stage 1's objective) on {len(z_rgb)} clips: {steps} steps, loss {_fmt(losses)}, "
        f"{time.perf_counter() - t0:.0f} s")
    return {"post_s": time.perf_counter() - t0}


@torch.no_grad()
def generate_rgb(wm: PointWorldModel, rgb0: np.ndarray, instruction: str, frames: int, seed: int) -> np.ndarray:
    """First frame (H, W, 3) uint8 -> (frames, H, W, 3) uint8, through the plain backbone and the codec."""
    s = wm.codec.temporal_factor
    z0, _ = wm.encode(rgb0[None, None], np.zeros((1, 1, *rgb0.shape), np.float32))
    gen = torch.Generator().manual_seed(seed)
    text = wm.text.encode([instruction]).to(wm.device)
    z = sample_rgb(wm.dit.transformer, z0, 1 + (frames - 1) // s, text, wm.text.null(1).to(wm.device),
                   steps=wm.cfg.sample_steps, cfg_scale=wm.cfg.cfg_scale, gen=gen, prediction=wm.cfg.dit_prediction)
    z = z * wm._stat("rgb_std", z) + wm._stat("rgb_mean", z)
    first = to_video(rgb_to_unit(rgb0[None, None]))
    out = wm.coding.decode_rgb(wm.codec.decode(z, None).cpu(), first)
    return ((out.permute(0, 2, 3, 4, 1).numpy()[0] + 1) * 127.5).clip(0, 255).round().astype(np.uint8)[:frames]


class _RGBOnly(WorldModel):
    def __init__(self, wm: PointWorldModel) -> None:
        self.wm = wm

    def generate(self, obs: Observation, instruction: str, horizon: int, seed: int) -> Rollout4D:
        if obs.rgb is None:
            raise ValueError("rgb-video generates from the first RGB frame: the observation has none")
        return Rollout4D(rgb=generate_rgb(self.wm, obs.rgb, instruction, horizon, seed), xyz=None)


class RGBVideoMethod(World4DBase):
    name = "rgb-video"
    stand_in_for = "LVP / Wan 2.1"

    def world_spec(self, world: WorldModelConfig) -> WorldModelConfig:
        return replace(world, joint_steps=0)  # stage 1 (RGB) only: the XYZ half is never trained

    def post_train_key(self) -> dict:
        return {"post_train": "rgb-only"}

    def post_train_world(self, pretrained: Path, clips: list[dict], instructions: list[str], steps: int, seed: int,
                         folder: Path, log, device: torch.device) -> None:
        wm = PointWorldModel.load(pretrained).to(device)
        post_train_rgb(wm, np.stack([c["rgb"] for c in clips]), instructions, steps, seed, log)
        wm.save(folder)

    def world_model(self) -> WorldModel:
        if "world" not in self.parts:
            raise RuntimeError("rgb-video has no trained parts: load(checkpoint) first")
        return _RGBOnly(self.parts["world"])
