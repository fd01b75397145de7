"""Latent codecs for videos (RGB, or XYZ pointmaps shown as 3-channel videos in [-1, 1]).

Both follow the Wan VAE's frame arithmetic: T = 1 + k * s_t frames -> 1 + k latent frames (the
first frame is encoded on its own, causally), spatial size divided by s_s.
- `WanVAECodec` wraps diffusers' `AutoencoderKLWan`, so a real Wan 2.1 / LVP VAE loads into it
  (`from_pretrained`); tests build it from a tiny random config.
- `LightCodec` is a small 3D-conv autoencoder that trains in minutes on CPU, for the CPU profiles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import torch
from torch import nn

from harness.core.progress import Meter
from methods.common.checkpoint import load_weights, read_config, save_checkpoint
from methods.common.low_precision import warn_if_slow


class LatentCodec(Protocol):
    latent_channels: int
    temporal_factor: int
    spatial_factor: int

    def encode(self, video: torch.Tensor) -> torch.Tensor:
        """(B, 3, T, H, W) in [-1, 1] -> (B, C, 1 + (T - 1) / s_t, H / s_s, W / s_s)."""
        ...

    def decode(self, latents: torch.Tensor) -> torch.Tensor: ...


def check_frames(t: int, s_t: int) -> None:
    if (t - 1) % s_t:
        raise ValueError(f"{t} frames: the codec needs 1 + k * {s_t} frames (e.g. {1 + s_t * ((t - 1) // s_t)})")


class WanVAECodec(nn.Module):
    """diffusers' Wan VAE, frozen; latents normalised by the VAE's own per-channel statistics."""

    def __init__(self, vae) -> None:
        super().__init__()
        self.vae = vae.eval().requires_grad_(False)
        cfg = vae.config
        self.latent_channels = int(cfg.z_dim)
        self.temporal_factor = 2 ** sum(bool(x) for x in cfg.temperal_downsample)
        self.spatial_factor = 2 ** (len(cfg.dim_mult) - 1)
        self.register_buffer("mean", torch.tensor(cfg.latents_mean[: self.latent_channels]).view(1, -1, 1, 1, 1))
        self.register_buffer("std", torch.tensor(cfg.latents_std[: self.latent_channels]).view(1, -1, 1, 1, 1))

    @classmethod
    def from_pretrained(cls, path: str | Path, subfolder: str | None = "vae") -> "WanVAECodec":
        from diffusers import AutoencoderKLWan

        return cls(AutoencoderKLWan.from_pretrained(str(path), subfolder=subfolder))

    @classmethod
    def tiny(cls, z_dim: int = 4) -> "WanVAECodec":
        """A random-initialised Wan VAE of about 2.5 M parameters (tests and code-path checks only)."""
        from diffusers import AutoencoderKLWan

        return cls(AutoencoderKLWan(base_dim=32, z_dim=z_dim, dim_mult=[1, 2, 2], num_res_blocks=1,
                                    temperal_downsample=[False, True],
                                    latents_mean=[0.0] * z_dim, latents_std=[1.0] * z_dim))

    @torch.no_grad()
    def encode(self, video: torch.Tensor) -> torch.Tensor:
        check_frames(video.shape[2], self.temporal_factor)
        z = self.vae.encode(video).latent_dist.mode()
        return (z - self.mean) / self.std

    @torch.no_grad()
    def decode(self, latents: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        if reference is not None:
            raise ValueError("the Wan VAE decodes from latents alone; decode(latents)")
        return self.vae.decode(latents * self.std + self.mean).sample.clamp(-1, 1)


@dataclass(frozen=True)
class LightCodecConfig:
    channels: int = 32
    latent_channels: int = 8
    temporal_factor: int = 4
    spatial_factor: int = 4  # a power of two: one stride-2 stage per factor of 2
    # Decode with the clip's first frame at full resolution beside the upsampled latents: edges
    # that frame 0 shows need not pass through the latent (where depth jumps, between the arm and
    # the floor behind it, a blurred edge is a point in mid-air). False: latents alone, as a VAE.
    reference: bool = False
    # The reconstruction loss: "mse", or "l1", whose per-pixel optimum is the median rather than the
    # mean. Where the codec is unsure whether the arm left a pixel, the mean of "left" and "stayed" is a
    # point in mid-air, which Chamfer distance charges the whole way to the nearest surface; the median
    # of a two-way split is one of the two.
    loss: str = "mse"
    # The convolutions' precision while training ("float32" | "bfloat16", autocast; the weights and
    # the optimiser stay float32, and encode/decode run in float32 after). On a CPU with AVX-512 BF16
    # a small codec's training step takes about half the time; its convolutions are most of a small
    # world model's training. On an AVX2-only CPU it is much slower than float32 (low_precision.py).
    train_dtype: str = "float32"

    def __post_init__(self) -> None:
        if self.loss not in CODEC_LOSSES:
            raise ValueError(f"light codec loss {self.loss!r}: choose one of {sorted(CODEC_LOSSES)}")
        if self.train_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"light codec train_dtype {self.train_dtype!r}: 'float32' or 'bfloat16'")


CODEC_LOSSES = {"mse": nn.functional.mse_loss, "l1": nn.functional.l1_loss}


class LightCodec(nn.Module):
    def __init__(self, cfg: LightCodecConfig = LightCodecConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.latent_channels, self.temporal_factor, self.spatial_factor = (
            cfg.latent_channels, cfg.temporal_factor, cfg.spatial_factor)
        stages = cfg.spatial_factor.bit_length() - 1
        c = cfg.channels
        # Spatial-only convolutions before the temporal stride: latent frame k sees frames 4k-3..4k only,
        # so the first latent is the first frame alone (what a rollout is conditioned on).
        enc = [nn.Conv3d(3, c, (1, 3, 3), padding=(0, 1, 1)), nn.SiLU()]
        for _ in range(stages):
            enc += [nn.Conv3d(c, c, (1, 4, 4), stride=(1, 2, 2), padding=(0, 1, 1)), nn.SiLU()]
        # Time: the first frame repeated s_t - 1 times in front, then stride s_t (causal, like Wan).
        enc += [nn.Conv3d(c, cfg.latent_channels, (cfg.temporal_factor, 1, 1), stride=(cfg.temporal_factor, 1, 1))]
        self.enc = nn.Sequential(*enc)
        dec = [nn.ConvTranspose3d(cfg.latent_channels, c, (cfg.temporal_factor, 1, 1),
                                  stride=(cfg.temporal_factor, 1, 1)), nn.SiLU()]
        for _ in range(stages):
            dec += [nn.ConvTranspose3d(c, c, (1, 4, 4), stride=(1, 2, 2), padding=(0, 1, 1)), nn.SiLU()]
        if cfg.reference:
            self.dec = nn.Sequential(*dec)
            self.ref = nn.Sequential(nn.Conv2d(3, c, 3, padding=1), nn.SiLU(), nn.Conv2d(c, c, 3, padding=1), nn.SiLU())
            self.head = nn.Sequential(nn.Conv3d(2 * c, c, (1, 3, 3), padding=(0, 1, 1)), nn.SiLU(),
                                      nn.Conv3d(c, 3, (1, 3, 3), padding=(0, 1, 1)))
        else:
            self.dec = nn.Sequential(*dec, nn.Conv3d(c, 3, (1, 3, 3), padding=(0, 1, 1)))

    def encode(self, video: torch.Tensor) -> torch.Tensor:
        s = self.cfg.temporal_factor
        check_frames(video.shape[2], s)
        # The layers before the temporal stride work per frame, so frame 0's padding copies are made
        # after them: the same result as padding the input, without convolving frame 0 s times.
        h = self.enc[:-1](video)
        return self.enc[-1](torch.cat([h[:, :, :1].expand(-1, -1, s - 1, -1, -1), h], dim=2))

    def decode(self, latents: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """latents -> (B, 3, T, H, W) in [-1, 1]; `reference` (B, 3, H, W), the clip's first frame,
        is required by a codec with `reference` and refused by one without."""
        if self.cfg.reference and reference is None:
            raise ValueError("this light codec decodes with the clip's first frame: pass reference=(B, 3, H, W)")
        if not self.cfg.reference and reference is not None:
            raise ValueError("this light codec was built without reference=True; decode(latents) alone")
        # The first latent unfolds into s frames of which the first s - 1 are padding; every layer
        # after the temporal one works per frame, so they are dropped there rather than at the end.
        out = self.dec[2:](self.dec[:2](latents)[:, :, self.cfg.temporal_factor - 1:])
        if self.cfg.reference:
            ref = self.ref(reference)[:, :, None].expand(-1, -1, out.shape[2], -1, -1)
            out = self.head(torch.cat([out, ref], dim=1))
        return torch.tanh(out)

    def fit(self, videos: torch.Tensor, steps: int = 200, lr: float = 2e-3, batch: int = 4, seed: int = 0,
            references: torch.Tensor | None = None) -> list[float]:
        """`references` (N, 3, H, W): each video's clip's first frame (a codec with `reference`)."""
        gen = torch.Generator().manual_seed(seed)
        opt = torch.optim.AdamW(self.parameters(), lr=lr)
        losses = []
        low = self.cfg.train_dtype == "bfloat16"
        warn_if_slow(self.cfg.train_dtype, "LightCodec")
        meter = Meter(steps, "train codec", unit="steps")
        for _ in range(steps):
            idx = torch.randint(0, len(videos), (min(batch, len(videos)),), generator=gen).to(videos.device)
            x = videos[idx]
            ref = references[idx] if references is not None else None
            with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=low):
                y = self.decode(self.encode(x), ref)
            loss = CODEC_LOSSES[self.cfg.loss](y.float(), x)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            meter.advance(note=f"loss {losses[-1]:.3f}")
        meter.close()
        return losses

    def save(self, directory: Path) -> None:
        save_checkpoint(self, self.cfg, directory, "codec")

    @classmethod
    def load(cls, directory: Path) -> "LightCodec":
        codec = cls(read_config(directory, "codec", LightCodecConfig))
        load_weights(codec, directory, "codec")
        return codec
