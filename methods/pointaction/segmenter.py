"""The robot mask on (predicted) RGB frames, behind one `Segmenter` interface.

- `LearnedSegmenter`: a small convolutional encoder-decoder trained here on simulator frames and
  their ground-truth robot masks. It is the default and stands in for SAM 3 (whose weights cannot
  be had here); numbers it produces are labelled as the stand-in's.
- `OracleSegmenter`: the simulator's own mask, for frames that have one (ground truth; an upper bound).
- `SAM3Segmenter`: the adapter for SAM 3 with the prompt "robot", used where a library that ships
  it and its weights exist.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import nn

from harness.core.errors import HarnessError
from methods.common.checkpoint import load_weights, read_config, save_checkpoint


class Segmenter(Protocol):
    name: str

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """(T, H, W, 3) uint8 -> (T, H, W) bool robot mask."""
        ...


class OracleSegmenter:
    """Returns the simulator's masks for the frames it was given them for."""

    name = "oracle (simulator mask)"

    def __init__(self, masks: np.ndarray) -> None:
        self.masks = np.asarray(masks, bool)

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        if rgb.shape[:3] != self.masks.shape:
            raise ValueError(f"the oracle has masks {self.masks.shape} for frames {rgb.shape[:3]}")
        return self.masks


class SAM3Segmenter:
    name = "SAM 3"

    @classmethod
    def unavailable_reason(cls, checkpoint: Path | None = None) -> str | None:
        """Why SAM 3 cannot segment here (asked when a suite is planned, before anything trains)."""
        try:
            import sam3  # noqa: F401  (the package that ships SAM 3)
        except ImportError:
            return "SAM 3 is not installed (pip install sam3, with its checkpoint; no model hub is reachable here)"
        if checkpoint is None or not Path(checkpoint).is_file():
            return f"SAM 3 checkpoint not found at {checkpoint}; pass the weights file"
        return "SAM 3 is installed, but its predictor is not wired into this harness yet"

    def __init__(self, checkpoint: Path | None = None, prompt: str = "robot") -> None:
        why = self.unavailable_reason(checkpoint)
        if why:
            raise HarnessError(f"{why}; use the learned segmenter, which stands in for it")


@dataclass(frozen=True)
class SegmenterConfig:
    model: str = "tiny"
    width: int = 8
    levels: int = 2
    lr: float = 3e-3


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.GroupNorm(1, cout), nn.SiLU(),
                         nn.Conv2d(cout, cout, 3, padding=1), nn.GroupNorm(1, cout), nn.SiLU())


class SegNet(nn.Module):
    """A U-Net: `levels` downsamplings by 2, skip connections, one logit per pixel."""

    def __init__(self, cfg: SegmenterConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = [cfg.width * 2 ** i for i in range(cfg.levels + 1)]
        self.down = nn.ModuleList([_block(3, w[0])] + [_block(w[i], w[i + 1]) for i in range(cfg.levels)])
        self.up = nn.ModuleList([nn.ConvTranspose2d(w[i + 1], w[i], 2, stride=2) for i in reversed(range(cfg.levels))])
        self.merge = nn.ModuleList([_block(2 * w[i], w[i]) for i in reversed(range(cfg.levels))])
        self.head = nn.Conv2d(w[0], 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else nn.functional.max_pool2d(x, 2))
            skips.append(x)
        skips.pop()
        for up, merge in zip(self.up, self.merge):
            x = merge(torch.cat([up(x), skips.pop()], dim=1))
        return self.head(x)[:, 0]


def _to_input(rgb: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(rgb), dtype=torch.float32).permute(0, 3, 1, 2) / 127.5 - 1.0


class LearnedSegmenter:
    name = "learned segmenter (stand-in for SAM 3)"

    def __init__(self, cfg: SegmenterConfig = SegmenterConfig()) -> None:
        self.cfg = cfg
        self.net = SegNet(cfg)

    def to(self, device: torch.device) -> "LearnedSegmenter":
        self.net.to(device)
        return self

    def fit(self, rgb: np.ndarray, masks: np.ndarray, steps: int = 200, batch: int = 16, seed: int = 0) -> list[float]:
        """Binary cross-entropy + soft Dice on (N, H, W, 3) frames and (N, H, W) masks."""
        gen = torch.Generator().manual_seed(seed)
        dev = next(self.net.parameters()).device  # the draws stay on the CPU generator
        x, y = _to_input(rgb).to(dev), torch.as_tensor(np.asarray(masks), dtype=torch.float32).to(dev)
        opt = torch.optim.AdamW(self.net.parameters(), lr=self.cfg.lr)
        losses = []
        self.net.train()
        for _ in range(steps):
            idx = torch.randint(0, len(x), (min(batch, len(x)),), generator=gen).to(dev)
            logits = self.net(x[idx])
            p = torch.sigmoid(logits)
            dice = 1 - (2 * (p * y[idx]).sum() + 1) / (p.sum() + y[idx].sum() + 1)
            loss = nn.functional.binary_cross_entropy_with_logits(logits, y[idx]) + dice
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        self.net.eval()
        return losses

    @torch.no_grad()
    def segment(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[1:3]
        k = 2 ** self.cfg.levels
        if h % k or w % k:
            raise ValueError(f"frames of {h}x{w} must be divisible by {k} for a {self.cfg.levels}-level segmenter")
        return (self.net(_to_input(rgb).to(next(self.net.parameters()).device)) > 0).cpu().numpy()

    def save(self, directory: Path) -> None:
        save_checkpoint(self.net, self.cfg, directory, "segmenter")

    @classmethod
    def load(cls, directory: Path) -> "LearnedSegmenter":
        seg = cls(read_config(directory, "segmenter", SegmenterConfig))
        load_weights(seg.net, directory, "segmenter")
        seg.net.eval()
        return seg


def mask_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    union = np.logical_or(pred, truth).sum()
    return float(np.logical_and(pred, truth).sum() / union) if union else 1.0
