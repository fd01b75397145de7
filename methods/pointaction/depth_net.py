"""Metric depth from a single RGB frame, for lifting predicted frames to point maps.

`LearnedDepth` is a small U-Net trained here on simulator RGB-D. It is a stand-in for
Depth-Anything-3, whose weights cannot be had here; numbers it produces are labelled as the
stand-in's. It reuses the segmenter's U-Net (one output channel per pixel) and predicts log-depth,
so that errors are relative (near and far pixels weigh alike) and the output is always positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from methods.common.checkpoint import load_weights, read_config, save_checkpoint
from methods.pointaction.segmenter import SegmenterConfig, SegNet

STEM = "depth_net"


@dataclass(frozen=True)
class DepthNetConfig:
    model: str = "tiny"
    width: int = 8
    levels: int = 2
    lr: float = 3e-3
    si_weight: float = 0.1  # weight of the scale-invariant term


def depth_unet(cfg: DepthNetConfig) -> SegNet:
    """The segmenter's U-Net at this width and depth: its one-channel head is the log-depth."""
    return SegNet(SegmenterConfig(width=cfg.width, levels=cfg.levels))


def _to_input(rgb: np.ndarray) -> torch.Tensor:
    # Same scaling as the segmenter: uint8 -> [-1, 1], channels first.
    return torch.as_tensor(rgb, dtype=torch.float32).permute(0, 3, 1, 2) / 127.5 - 1.0


def log_depth_loss(pred_log: torch.Tensor, depth: torch.Tensor, si_weight: float = 0.1) -> torch.Tensor:
    """L1 on log depth over valid pixels (depth > 0), plus the scale-invariant variance of the
    per-image log error (Eigen et al.), which rewards the right relative layout even when the
    overall scale is still off."""
    valid = depth > 0
    diff = (pred_log - torch.log(depth.clamp_min(1e-6))) * valid
    n = valid.sum(dim=(1, 2)).clamp_min(1)
    l1 = diff.abs().sum() / valid.sum().clamp_min(1)
    mean = diff.sum(dim=(1, 2)) / n
    var = (diff.pow(2).sum(dim=(1, 2)) / n - mean.pow(2)).clamp_min(0)
    return l1 + si_weight * var.mean()


class LearnedDepth:
    name = "learned monocular depth (stand-in for Depth-Anything-3)"

    def __init__(self, cfg: DepthNetConfig = DepthNetConfig()) -> None:
        self.cfg = cfg
        self.net = depth_unet(cfg)
        self._fitted = False

    def to(self, device: torch.device) -> "LearnedDepth":
        self.net.to(device)
        return self

    def _check(self, rgb: np.ndarray) -> None:
        if rgb.ndim != 4 or rgb.shape[-1] != 3:
            raise ValueError(f"expected (N, H, W, 3) uint8 frames, got shape {rgb.shape}")
        h, w = rgb.shape[1:3]
        k = 2 ** self.cfg.levels
        if h % k or w % k:
            raise ValueError(f"frames of {h}x{w} must be divisible by {k} for a {self.cfg.levels}-level depth net")

    def fit(self, rgb: np.ndarray, depth: np.ndarray, steps: int = 200, batch: int = 16,
            seed: int = 0) -> list[float]:
        """Train on (N, H, W, 3) uint8 frames and (N, H, W) float32 depth in metres (0 = no return).
        Batches are drawn from a generator seeded by `seed`, so a run is repeatable from the same
        initial weights."""
        rgb, depth = np.asarray(rgb), np.asarray(depth, np.float32)
        self._check(rgb)
        if depth.shape != rgb.shape[:3]:
            raise ValueError(f"depth {depth.shape} does not match frames {rgb.shape[:3]}")
        if not (depth > 0).any():
            raise ValueError("depth has no valid pixels (all are 0 = no return)")
        gen = torch.Generator().manual_seed(seed)
        dev = next(self.net.parameters()).device  # the draws stay on the CPU generator
        x, y = _to_input(rgb).to(dev), torch.as_tensor(depth).to(dev)
        if not self._fitted:
            # Start the head at the training set's mean log depth: the net then only learns the layout.
            with torch.no_grad():
                self.net.head.bias.fill_(float(torch.log(y[y > 0]).mean()))
        opt = torch.optim.AdamW(self.net.parameters(), lr=self.cfg.lr)
        losses = []
        self.net.train()
        for _ in range(steps):
            idx = torch.randint(0, len(x), (min(batch, len(x)),), generator=gen).to(dev)
            loss = log_depth_loss(self.net(x[idx]), y[idx], self.cfg.si_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        self.net.eval()
        self._fitted = True
        return losses

    @torch.no_grad()
    def predict(self, rgb: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) uint8 -> (N, H, W) float32 depth in metres."""
        rgb = np.asarray(rgb)
        self._check(rgb)
        self.net.eval()
        x = _to_input(rgb).to(next(self.net.parameters()).device)
        return torch.exp(self.net(x)).cpu().numpy().astype(np.float32)

    def save(self, directory: Path) -> None:
        save_checkpoint(self.net, self.cfg, directory, STEM)

    @classmethod
    def load(cls, directory: Path) -> "LearnedDepth":
        model = cls(read_config(directory, STEM, DepthNetConfig))
        load_weights(model.net, directory, STEM)
        model.net.eval()
        model._fitted = True
        return model


def abs_rel(pred: np.ndarray, truth: np.ndarray) -> float:
    """Mean |pred - truth| / truth over pixels with a return (truth > 0)."""
    pred, truth = np.asarray(pred, np.float64), np.asarray(truth, np.float64)
    valid = truth > 0
    if not valid.any():
        raise ValueError("no valid pixels (truth > 0) to score")
    return float(np.mean(np.abs(pred[valid] - truth[valid]) / truth[valid]))
