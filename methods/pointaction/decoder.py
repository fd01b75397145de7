"""PointAction's point-to-action decoder, as the paper describes it.

Per frame: FPS to N robot points, a shared PointNet-style encoder -> one feature per frame. The
ablation's other decoder inputs are configs of the same network (`inputs`): full-scene points, robot
and scene points through two encoders (features concatenated), RGB frames through a small CNN, or
RGB + robot points. The noisy action of each of the T = 49 chunk steps is concatenated with its frame's point feature,
projected to the DiT width, given a learned positional embedding, and denoised by AdaLN blocks whose
only conditioning is the diffusion step and the first-frame robot state. Epsilon prediction, a
100-step schedule (squaredcos_cap_v2, as DP3), DDIM with 10 steps at inference. Training augments
the points with dropout (up to 20 %) and Gaussian jitter (sigma 0.01, in normalised units); the
saved weights are an exponential moving average, as diffusion_policy / DP3 save.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import torch
from torch import nn

from harness.core.progress import Meter
from methods.common.checkpoint import load_weights, read_config, save_checkpoint
from methods.common.dit import AdaLNBlock, FinalLayer, timestep_embedding
from methods.common.low_precision import bf16_matmuls
from methods.common.point_encoder import PointNetEncoder

POINT_INPUTS = ("robot", "scene")  # (B, T, N, 3) world-frame points
IMAGE_INPUTS = ("rgb",)  # (B, T, 3, H, W) in [-1, 1]
INPUTS = POINT_INPUTS + IMAGE_INPUTS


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
    point_widths: tuple[int, ...] = (64, 128, 256)  # the shared per-point MLP (3D Diffusion Policy's)
    frame_width: int = 32  # the RGB inputs' CNN: channels of its first layer (then 2x, 4x)
    train_steps: int = 100
    infer_steps: int = 10
    point_dropout: float = 0.2
    # In the points' normalised box (half-width ~0.4 m): 0.01 is ~4 mm. 0.05 (~2 cm) capped the decoder's
    # precision at ~1 cm, too coarse to grasp a 4 cm cube (oracle-4d PickCube 1/10 -> 5/8).
    jitter: float = 0.01
    lr: float = 5e-4
    weight_decay: float = 1e-4
    # An exponential moving average of the weights is what is saved (diffusion_policy's EMAModel:
    # decay 1 - (1 + step) ** -ema_power, at most 0.9999); 0 saves the raw weights.
    ema_power: float = 0.75
    # Noise draws per encoded example in training: the point encoder is most of a step's cost, the
    # denoiser little, so each example's features serve several (noise, step) pairs.
    noise_draws: int = 1
    # Training precision of the linear and convolution layers (methods/common/low_precision.py): "bfloat16"
    # multiplies in bfloat16 against float32 weights; attention, norms and the loss stay float32.
    train_dtype: str = "float32"
    inputs: tuple[str, ...] = ("robot",)  # the paper's decoder reads robot points only

    def __post_init__(self) -> None:
        object.__setattr__(self, "inputs", tuple(self.inputs))  # JSON configs give lists
        object.__setattr__(self, "point_widths", tuple(self.point_widths))
        bad = [i for i in self.inputs if i not in INPUTS]
        if bad or not self.inputs or len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f"DecoderConfig.inputs {self.inputs!r}: expected distinct names among {INPUTS}")
        if self.train_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"DecoderConfig.train_dtype {self.train_dtype!r}: 'float32' or 'bfloat16'")


class FrameCNN(nn.Module):
    """(B, T, 3, H, W) -> (B, T, out_dim): a small strided CNN per frame, global average pooled, so
    any frame size works."""

    def __init__(self, out_dim: int, width: int = 32) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, width, 4, 2, 1), nn.SiLU(), nn.Conv2d(width, 2 * width, 4, 2, 1), nn.SiLU(),
            nn.Conv2d(2 * width, 4 * width, 4, 2, 1), nn.SiLU(), nn.AdaptiveAvgPool2d(1), nn.Flatten(),
            nn.Linear(4 * width, out_dim), nn.LayerNorm(out_dim))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        b, t = frames.shape[:2]
        return self.net(frames.flatten(0, 1)).reshape(b, t, -1)


class PointActionDecoder(nn.Module):
    def __init__(self, cfg: DecoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        # One encoder per input (robot and scene points get separate weights: "two encoders").
        self.encoders = nn.ModuleDict({
            name: (PointNetEncoder(cfg.point_widths, out_dim=cfg.point_feature) if name in POINT_INPUTS
                   else FrameCNN(cfg.point_feature, cfg.frame_width))
            for name in cfg.inputs})
        self.inp = nn.Linear(cfg.action_dim + cfg.point_feature * len(cfg.inputs), cfg.hidden)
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
    def forward(self, noisy: torch.Tensor, t: torch.Tensor, inputs: Mapping[str, torch.Tensor] | torch.Tensor,
                state: torch.Tensor) -> torch.Tensor:
        """noisy (B, T, D) normalised actions, t (B,) steps, inputs {name: normalised (B, T, N, 3)
        points or (B, T, 3, H, W) frames} (a bare tensor = robot points), state (B, S) normalised ->
        predicted noise (B, T, D)."""
        return self.denoise(noisy, t, self.encode(inputs), state)

    def encode(self, inputs: Mapping[str, torch.Tensor] | torch.Tensor) -> torch.Tensor:
        """Normalised inputs -> per-frame features (B, T, F * len(inputs))."""
        inputs = self._as_inputs(inputs)
        return torch.cat([self.encoders[name](inputs[name]) for name in self.cfg.inputs], dim=-1)

    def denoise(self, noisy: torch.Tensor, t: torch.Tensor, feats: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        x = self.inp(torch.cat([noisy, feats], dim=-1)) + self.pos[:, : noisy.shape[1]]
        cond = self.t_mlp(timestep_embedding(t, self.cfg.hidden)) + self.s_mlp(state)
        for block in self.blocks:
            x = block(x, cond)
        return self.final(x, cond)

    def _as_inputs(self, inputs) -> Mapping[str, torch.Tensor]:
        if isinstance(inputs, torch.Tensor):
            inputs = {"robot": inputs}
        missing = [n for n in self.cfg.inputs if n not in inputs]
        if missing:
            raise ValueError(f"decoder with inputs {self.cfg.inputs} was given {sorted(inputs)}; missing {missing}")
        return inputs

    # -- normalisation --------------------------------------------------------------------
    def fit_normalisation(self, actions: np.ndarray, states: np.ndarray, points: np.ndarray) -> None:
        """`points`: every point input's points together (one world-frame box for all of them)."""
        a = torch.as_tensor(actions.reshape(-1, actions.shape[-1]), dtype=torch.float32)
        s = torch.as_tensor(states.reshape(-1, states.shape[-1]), dtype=torch.float32)
        p = torch.as_tensor(points.reshape(-1, 3), dtype=torch.float32)
        # Actions to [-1, 1] by their range (diffusion_policy's limits normaliser): DDIM clips its
        # clean-sample estimate to [-1, 1], which with mean/std scaling would cut off the extremes
        # of a trajectory (the lowest point of a grasp, the top of a lift).
        lo_a, hi_a = a.min(0).values, a.max(0).values
        self.action_mean.copy_((lo_a + hi_a) / 2)
        self.action_std.copy_(((hi_a - lo_a) / 2).clamp_min(1e-3))
        self.state_mean.copy_(s.mean(0))
        self.state_std.copy_(s.std(0).clamp_min(1e-3))
        lo, hi = p.min(0).values, p.max(0).values
        self.point_center.copy_((lo + hi) / 2)
        self.point_scale.copy_(((hi - lo) / 2).max().clamp_min(1e-3))

    def norm_points(self, p: torch.Tensor) -> torch.Tensor:
        return (p - self.point_center) / self.point_scale

    def norm_state(self, s: torch.Tensor) -> torch.Tensor:
        return (s - self.state_mean) / self.state_std

    def norm_inputs(self, inputs, gen: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Points into the training box (augmented when `gen` is given: training); frames as given."""
        out = {}
        for name, x in self._as_inputs(inputs).items():
            if name in POINT_INPUTS and name in self.cfg.inputs:
                x = self.norm_points(x)
                out[name] = augment_points(x, self.cfg, gen) if gen is not None else x
            elif name in self.cfg.inputs:
                out[name] = x
        return out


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
    out = torch.gather(points, 2, idx.to(points.device)[..., None].expand(b, t, n, 3))
    return out + (torch.randn(out.shape, generator=gen) * cfg.jitter).to(points.device)


def training_loss(model: PointActionDecoder, ddpm, batch: dict, gen: torch.Generator) -> torch.Tensor:
    cfg = model.cfg
    k = cfg.noise_draws
    actions = ((batch["actions"] - model.action_mean) / model.action_std).repeat(k, 1, 1)
    feats = model.encode(model.norm_inputs({n: batch[n] for n in cfg.inputs}, gen)).repeat(k, 1, 1)
    state = model.norm_state(batch["state"]).repeat(k, 1)
    noise = torch.randn(actions.shape, generator=gen).to(actions.device)
    t = torch.randint(0, cfg.train_steps, (actions.shape[0],), generator=gen).to(actions.device)
    noisy = ddpm.add_noise(actions, noise, t)
    return torch.nn.functional.mse_loss(model.denoise(noisy, t, feats, state), noise)


@torch.no_grad()
def sample_actions(model: PointActionDecoder, ddim, inputs, state: torch.Tensor,
                   gen: torch.Generator) -> torch.Tensor:
    """DDIM, `infer_steps` steps: inputs ((B, T, N, 3) robot points, or a dict by input name) +
    (B, S) first-frame state -> (B, T, D) actions, on the CPU. The inputs go to the model's device."""
    cfg = model.cfg
    device = model.action_mean.device
    ddim.set_timesteps(cfg.infer_steps)
    p = model.norm_inputs({k: v.to(device) for k, v in model._as_inputs(inputs).items()})
    s = model.norm_state(state.to(device))
    any_input = next(iter(p.values()))
    x = torch.randn((any_input.shape[0], any_input.shape[1], cfg.action_dim), generator=gen).to(device)
    # The inputs' features do not depend on the step: encoded once, not once a step (the point encoder was
    # 73 % of a paper-size plan's FLOPs; benchmarks/bench_decoder.py). The same actions to the bit.
    feats = model.encode(p)
    for t in ddim.timesteps:
        eps = model.denoise(x, t.expand(x.shape[0]).to(device), feats, s)
        x = ddim.step(eps, t, x).prev_sample
    return (x * model.action_std + model.action_mean).cpu()


def save_decoder(model: PointActionDecoder, directory: Path) -> None:
    """safetensors weights + JSON config (never pickle)."""
    save_checkpoint(model, model.cfg, directory, "decoder")


def load_decoder(directory: Path) -> PointActionDecoder:
    model = PointActionDecoder(read_config(directory, "decoder", DecoderConfig))
    load_weights(model, directory, "decoder")
    return model


def decoder_dataset(clips: list[dict], inputs: tuple[str, ...], n_points: int, seed: int = 0,
                    windowed: bool = False) -> dict[str, np.ndarray]:
    """Decoder training data from demo clips in the chunk time base (DemoSet.chunks: frame j is control
    step j * stride, the last frame repeating once the episode has ended; action j the ee_pose target
    of steps j * stride ... j * stride + stride - 1): "actions" in the decoder's action space, "state"
    (the first frame's, or every frame's when `windowed`), and each input from the ground truth: robot
    points (the simulator's robot mask on the XYZ pointmap, FPS to n_points), scene points (FPS over
    every valid pixel), RGB frames."""
    from methods.pointaction import action_space

    data: dict[str, list] = {"actions": [], "state": []}
    for c in clips:
        data["actions"].append(action_space.to_decoder(c["ee_pose"]))
        data["state"].append(c["state"] if windowed else c["state"][0])
        for k, x in frame_inputs(c, inputs, n_points, seed=seed + c["episode_index"] * 1000).items():
            data.setdefault(k, []).append(x)
    return {k: np.stack(v).astype(np.float32) for k, v in data.items()}


def frame_inputs(frames: dict, inputs: tuple[str, ...], n_points: int, seed: int = 0) -> dict[str, np.ndarray]:
    """A clip's decoder inputs: {"robot": (T, n, 3), "scene": (T, n, 3), "rgb": (T, 3, H, W) float in
    [-1, 1]} from its "xyz" (T, H, W, 3), "robot_mask" (T, H, W) and "rgb" (T, H, W, 3) uint8 (and
    "valid" (T, H, W), pixels with a depth return, when known). A frame whose robot mask is empty
    borrows the nearest frame's robot points (a segmenter can miss the robot in a blurry frame)."""
    from methods.common.fps import farthest_point_sample

    out = {}
    xyz = frames.get("xyz")
    if "robot" in inputs:
        masks = frames["robot_mask"]
        have = [i for i in range(len(masks)) if masks[i].any()]
        pts = []
        for i in range(len(masks)):
            j = min(have, key=lambda k: abs(k - i)) if have else None
            pts.append(farthest_point_sample(xyz[j][masks[j]], n_points, seed + i) if j is not None
                       else np.zeros((n_points, 3), np.float32))
        out["robot"] = np.stack(pts)
    if "scene" in inputs:
        valid = frames.get("valid")
        out["scene"] = np.stack([farthest_point_sample(x[valid[i]] if valid is not None else x, n_points, seed + i)
                                 for i, x in enumerate(xyz)])
    if "rgb" in inputs:
        rgb = np.asarray(frames["rgb"], np.float32)
        while rgb.shape[1] > 32 and rgb.shape[1] % 2 == 0 and rgb.shape[2] % 2 == 0:  # 2x2 means down to 32 px:
            rgb = rgb.reshape(rgb.shape[0], rgb.shape[1] // 2, 2, rgb.shape[2] // 2, 2, 3).mean((2, 4))  # CPU cost
        out["rgb"] = rgb.transpose(0, 3, 1, 2) / 127.5 - 1.0
    return out


def train_decoder(model: PointActionDecoder, data: dict, steps: int, batch: int = 16, seed: int = 0,
                  device: torch.device | None = None) -> list[float]:
    """Fit normalisation on `data` (numpy arrays: "actions", "state" and each input), then train
    on `device` (default: the model's; the draws come from a CPU generator whatever it is). Returns
    the loss per step.

    Either one chunk per example ("actions" (N, chunk, D), "state" (N, S): the first frame's), or
    longer demo windows ("actions" (N, L, D) with L > chunk, "state" (N, L, S)): each draw then takes
    a random chunk-long window of an example, its first frame's state as the condition (what a
    closed-loop re-plan from mid-episode sees, and L - chunk + 1 times the open loop's examples)."""
    cfg = model.cfg
    pts = [data[k] for k in cfg.inputs if k in POINT_INPUTS]
    windowed = data["actions"].shape[1] > cfg.chunk
    if windowed and data["state"].ndim != 3:
        raise ValueError(f"decoder data: actions are {data['actions'].shape[1]} steps long (> chunk {cfg.chunk}), "
                         f"so state must be per step (N, L, S), got {data['state'].shape}")
    model.fit_normalisation(data["actions"], data["state"],
                            np.concatenate([p.reshape(-1, 3) for p in pts]) if pts else np.zeros((1, 3), np.float32))
    device = device or next(model.parameters()).device
    model.to(device)
    tensors = {k: torch.as_tensor(v).to(device) for k, v in data.items()}
    ddpm, _ = schedulers(cfg)
    # fused: one kernel for every parameter (the small decoder's step 6.3 -> 2.1 ms of ~106 ms on CPU).
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, steps))
    ema = [p.detach().clone() for p in model.parameters()] if cfg.ema_power > 0 else None
    gen = torch.Generator().manual_seed(seed)
    n, length = tensors["actions"].shape[:2]
    losses = []
    model.train()
    meter = Meter(steps, "train decoder", unit="steps")
    with bf16_matmuls(model, enabled=cfg.train_dtype == "bfloat16"), meter:
        for step in range(steps):
            idx = torch.randint(0, n, (min(batch, n),), generator=gen).to(device)
            draw = {k: v[idx] for k, v in tensors.items()}
            if windowed:
                starts = torch.randint(0, length - cfg.chunk + 1, (len(idx),), generator=gen).to(device)
                draw = _windows(draw, starts, cfg.chunk)
            loss = training_loss(model, ddpm, draw, gen)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            if ema is not None:
                decay = min(0.9999, 1.0 - (1.0 + step) ** -cfg.ema_power)
                with torch.no_grad():
                    for e, p in zip(ema, model.parameters()):
                        e.lerp_(p, 1.0 - decay)
            losses.append(loss.item())
            meter.advance(note=f"loss {losses[-1]:.3f}")
    if ema is not None:
        with torch.no_grad():
            for e, p in zip(ema, model.parameters()):
                p.copy_(e)
    model.eval()
    return losses


def _windows(draw: dict, start: torch.Tensor, chunk: int) -> dict:
    """Per example b, steps start[b] ... start[b] + chunk - 1 of every per-step array; the state of
    the window's first step."""
    rows = torch.arange(len(start), device=start.device)[:, None]
    steps = start[:, None] + torch.arange(chunk, device=start.device)
    out = {k: v[rows, steps] for k, v in draw.items() if k != "state"}
    out["state"] = draw["state"][rows[:, 0], start]
    return out
