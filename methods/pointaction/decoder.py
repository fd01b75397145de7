"""PointAction's point-to-action decoder, as the paper describes it.

Per frame: FPS to N robot points, a shared PointNet-style encoder -> one feature per frame. The
noisy action of each of the T = 49 chunk steps is concatenated with its frame's point feature,
projected to the DiT width, given a learned positional embedding, and denoised by AdaLN blocks whose
only conditioning is the diffusion step and the first-frame robot state. Epsilon prediction, a
100-step schedule (squaredcos_cap_v2, as DP3), DDIM with 10 steps at inference. Training augments
the points with dropout (up to 20 %) and Gaussian jitter (sigma 0.05, in normalised units).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from methods.common.checkpoint import load_weights, preset, read_config, save_checkpoint
from methods.common.dit import AdaLNBlock, FinalLayer, timestep_embedding
from methods.common.point_encoder import PointNetEncoder

# Sizes by profile; `paper` is the paper's decoder (512 points, width 256, 6 blocks, 4 heads).
PRESETS = {
    "tiny": dict(n_points=64, hidden=64, depth=2, heads=2, point_feature=32),
    "small": dict(n_points=256, hidden=128, depth=4, heads=4, point_feature=64),
    "paper": dict(n_points=512, hidden=256, depth=6, heads=4, point_feature=64),
}


@dataclass(frozen=True)
class DecoderConfig:
    model: str = "tiny"
    chunk: int = 49
    action_dim: int = 7  # the ee_pose convention (tasks/control.py)
    state_dim: int = 16
    n_points: int = 64
    hidden: int = 64
    depth: int = 2
    heads: int = 2
    point_feature: int = 32
    train_steps: int = 100
    infer_steps: int = 10
    point_dropout: float = 0.2
    jitter: float = 0.05
    lr: float = 5e-4
    weight_decay: float = 1e-4

    @classmethod
    def preset(cls, model: str, **overrides) -> "DecoderConfig":
        return preset(cls, PRESETS, model, **overrides)


class PointActionDecoder(nn.Module):
    def __init__(self, cfg: DecoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.points = PointNetEncoder(out_dim=cfg.point_feature)
        self.inp = nn.Linear(cfg.action_dim + cfg.point_feature, cfg.hidden)
        self.pos = nn.Parameter(torch.zeros(1, cfg.chunk, cfg.hidden))
        nn.init.normal_(self.pos, std=0.02)
        self.t_mlp = nn.Sequential(nn.Linear(cfg.hidden, cfg.hidden), nn.SiLU(), nn.Linear(cfg.hidden, cfg.hidden))
        self.s_mlp = nn.Sequential(nn.Linear(cfg.state_dim, cfg.hidden), nn.SiLU(), nn.Linear(cfg.hidden, cfg.hidden))
        self.blocks = nn.ModuleList(AdaLNBlock(cfg.hidden, cfg.heads) for _ in range(cfg.depth))
        self.final = FinalLayer(cfg.hidden, cfg.action_dim)
        # Normalisation statistics, stored with the weights (set from the training set).
        self.register_buffer("action_mean", torch.zeros(cfg.action_dim))
        self.register_buffer("action_std", torch.ones(cfg.action_dim))
        self.register_buffer("state_mean", torch.zeros(cfg.state_dim))
        self.register_buffer("state_std", torch.ones(cfg.state_dim))
        self.register_buffer("point_center", torch.zeros(3))
        self.register_buffer("point_scale", torch.ones(()))

    # -- the network ----------------------------------------------------------------------
    def forward(self, noisy: torch.Tensor, t: torch.Tensor, points: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """noisy (B, T, D) normalised actions, t (B,) steps, points (B, T, N, 3) normalised,
        state (B, S) normalised -> predicted noise (B, T, D)."""
        feats = self.points(points)
        x = self.inp(torch.cat([noisy, feats], dim=-1)) + self.pos[:, : noisy.shape[1]]
        cond = self.t_mlp(timestep_embedding(t, self.cfg.hidden)) + self.s_mlp(state)
        for block in self.blocks:
            x = block(x, cond)
        return self.final(x, cond)

    # -- normalisation --------------------------------------------------------------------
    def fit_normalisation(self, actions: np.ndarray, states: np.ndarray, points: np.ndarray) -> None:
        a = torch.as_tensor(actions.reshape(-1, actions.shape[-1]), dtype=torch.float32)
        s = torch.as_tensor(states.reshape(-1, states.shape[-1]), dtype=torch.float32)
        p = torch.as_tensor(points.reshape(-1, 3), dtype=torch.float32)
        self.action_mean.copy_(a.mean(0))
        self.action_std.copy_(a.std(0).clamp_min(1e-3))
        self.state_mean.copy_(s.mean(0))
        self.state_std.copy_(s.std(0).clamp_min(1e-3))
        lo, hi = p.min(0).values, p.max(0).values
        self.point_center.copy_((lo + hi) / 2)
        self.point_scale.copy_(((hi - lo) / 2).max().clamp_min(1e-3))

    def norm_points(self, p: torch.Tensor) -> torch.Tensor:
        return (p - self.point_center) / self.point_scale

    def norm_state(self, s: torch.Tensor) -> torch.Tensor:
        return (s - self.state_mean) / self.state_std


def schedulers(cfg: DecoderConfig):
    from diffusers import DDIMScheduler, DDPMScheduler

    common = dict(num_train_timesteps=cfg.train_steps, beta_schedule="squaredcos_cap_v2", clip_sample=True,
                  prediction_type="epsilon")
    return DDPMScheduler(**common), DDIMScheduler(**common)


def augment_points(points: torch.Tensor, cfg: DecoderConfig, gen: torch.Generator) -> torch.Tensor:
    """Point dropout (each frame loses up to `point_dropout` of its points, replaced by copies of
    kept ones, so shapes stay fixed) and isotropic Gaussian jitter."""
    b, t, n, _ = points.shape
    keep = torch.rand(b, t, n, generator=gen) >= torch.rand(b, t, 1, generator=gen) * cfg.point_dropout
    keep[..., 0] = True
    idx = torch.where(keep, torch.arange(n).expand(b, t, n), torch.zeros(b, t, n, dtype=torch.long))
    out = torch.gather(points, 2, idx[..., None].expand(b, t, n, 3))
    return out + torch.randn(out.shape, generator=gen) * cfg.jitter


def training_loss(model: PointActionDecoder, ddpm, batch: dict, gen: torch.Generator) -> torch.Tensor:
    cfg = model.cfg
    actions = (batch["actions"] - model.action_mean) / model.action_std
    points = augment_points(model.norm_points(batch["points"]), cfg, gen)
    state = model.norm_state(batch["state"])
    noise = torch.randn(actions.shape, generator=gen)
    t = torch.randint(0, cfg.train_steps, (actions.shape[0],), generator=gen)
    noisy = ddpm.add_noise(actions, noise, t)
    return torch.nn.functional.mse_loss(model(noisy, t, points, state), noise)


@torch.no_grad()
def sample_actions(model: PointActionDecoder, ddim, points: torch.Tensor, state: torch.Tensor,
                   gen: torch.Generator) -> torch.Tensor:
    """DDIM, `infer_steps` steps: (B, T, N, 3) points + (B, S) first-frame state -> (B, T, D) actions."""
    cfg = model.cfg
    ddim.set_timesteps(cfg.infer_steps)
    p, s = model.norm_points(points), model.norm_state(state)
    x = torch.randn((points.shape[0], points.shape[1], cfg.action_dim), generator=gen)
    for t in ddim.timesteps:
        eps = model(x, t.expand(x.shape[0]), p, s)
        x = ddim.step(eps, t, x).prev_sample
    return x * model.action_std + model.action_mean


def save_decoder(model: PointActionDecoder, directory: Path) -> None:
    """safetensors weights + JSON config (never pickle)."""
    save_checkpoint(model, model.cfg, directory, "decoder")


def load_decoder(directory: Path) -> PointActionDecoder:
    model = PointActionDecoder(read_config(directory, "decoder", DecoderConfig))
    load_weights(model, directory, "decoder")
    return model


def dataset_from_demos(root: Path, n_points: int, frames: int = 49) -> dict:
    """Decoder training data from a recorded demo set: ground-truth robot points per frame (the
    simulator's robot mask on the XYZ pointmap, FPS to n_points), ee_pose actions at the same 49
    frames, and the first-frame robot state."""
    import pandas as pd

    from methods.common.fps import farthest_point_sample
    from tasks.demos import read_episode
    from tasks.importers import LeRobotV3

    ds = LeRobotV3(root)
    data = pd.read_parquet(Path(root) / ds.info["data_path"].format(chunk_index=0, file_index=0))
    points, actions, states = [], [], []
    for e in ds.episodes["episode_index"]:
        ep = read_episode(root, int(e), frames=frames)
        ee = np.array(data[data["episode_index"] == e].sort_values("frame_index")["action.ee_pose"].tolist(),
                      np.float32)[ep["indices"]]
        pts = [farthest_point_sample(x[m], n_points, seed=int(e) * 1000 + i)
               for i, (x, m) in enumerate(zip(ep["xyz"], ep["robot_mask"]))]
        points.append(np.stack(pts))
        actions.append(ee)
        states.append(ep["state"][0])
    return {"points": np.stack(points).astype(np.float32), "actions": np.stack(actions),
            "state": np.stack(states).astype(np.float32)}
