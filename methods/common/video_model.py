"""PointAction's joint RGB-XYZ video model on diffusers' `WanTransformer3DModel`.

As the paper (and 4DNeX) describe it: RGB and XYZ latents are concatenated along the width; a
learned modality embedding per half (zero-initialised) is added after patchify; both halves get the
same RoPE positions (Wan's 3D RoPE computed for half the width, repeated), so matching RGB and XYZ
tokens share positions. Training is flow matching (target v = eps - z) with a Diffusion-Forcing
split: a history of latent frames with its own noise level (clean with probability 0.5) and a
future whose loss is taken. Because the backbone is the Wan class itself, a real Wan 2.1 / LVP
transformer loads into the same code (`from_pretrained`); tests use a tiny random config.
"""

from __future__ import annotations

import dataclasses

from dataclasses import dataclass

import torch
from torch import nn

from methods.common.checkpoint import preset

PRESETS = {
    # About 1 M parameters: seconds per step on CPU.
    "tiny": dict(heads=4, head_dim=32, layers=4, ffn_dim=256, text_dim=64, freq_dim=64),
    "small": dict(heads=8, head_dim=32, layers=8, ffn_dim=1024, text_dim=128, freq_dim=128),
    # Wan 2.1 14B's transformer (the LVP backbone); for a GPU cluster, never built in tests.
    "paper": dict(heads=40, head_dim=128, layers=40, ffn_dim=13824, text_dim=4096, freq_dim=256),
}


@dataclass(frozen=True)
class VideoModelConfig:
    model: str = "tiny"
    latent_channels: int = 4
    heads: int = 4
    head_dim: int = 32
    layers: int = 4
    ffn_dim: int = 256
    text_dim: int = 64
    freq_dim: int = 64
    p_clean_history: float = 0.5
    # The probability that a training clip's history is its first latent frame alone (else its length
    # is uniform in 1 .. F-1): what every rollout from one observation is given.
    p_single_history: float = 0.0
    # What the transformer outputs (PREDICTIONS): "velocity" (Wan's, and so any real checkpoint's) or
    # "sample", the clean latent, turned into a velocity for the loss and the sampler (`velocity`).
    prediction: str = "velocity"

    def __post_init__(self) -> None:
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"video model prediction {self.prediction!r}: choose one of {list(PREDICTIONS)}")

    @classmethod
    def preset(cls, model: str, **overrides) -> "VideoModelConfig":
        return preset(cls, PRESETS, model, **overrides)


# Why "sample": to output a velocity eps - z a transformer must first copy its noisy input back out,
# and a small one trained briefly does it badly, so every step adds noise of its own (held-out Lift,
# the tiny DiT at 1600 + 1600 steps: one velocity step from pure noise, which is the conditional mean
# if the model were right, decodes to Chamfer-L1 0.0113, worse than the training set's mean latent,
# 0.0062). A clean-latent output is the conditional mean directly, as in JiT ("Back to Basics: Let
# Denoising Generative Models Denoise", Li & He 2025). Its loss is on the clean latent (_prediction_loss).
PREDICTIONS = ("velocity", "sample")
# Noise level below which a predicted clean latent's velocity is taken at this level instead: the
# division by tau (`velocity`) would otherwise blow up the error of an almost clean frame.
MIN_TAU = 0.05


def velocity(out: torch.Tensor, noisy: torch.Tensor, tau: torch.Tensor, prediction: str) -> torch.Tensor:
    """The transformer's output as a flow-matching velocity. tau: noise levels in [0, 1], (B, F) per
    latent frame; noisy = (1 - tau) z + tau eps, so v = eps - z = (noisy - z) / tau."""
    if prediction == "velocity":
        return out
    return (noisy - out) / tau.clamp_min(MIN_TAU)[:, None, :, None, None]


class SameRoPE(nn.Module):
    """Wan's RoPE for half the (joint) width, repeated for the second half."""

    def __init__(self, rope: nn.Module) -> None:
        super().__init__()
        self.rope = rope

    def forward(self, hidden_states: torch.Tensor):
        b, c, f, h, w = hidden_states.shape
        p_t, p_h, p_w = self.rope.patch_size
        cos, sin = self.rope(hidden_states[..., : w // 2])
        grid = (f // p_t, h // p_h, (w // 2) // p_w)

        def twice(x):
            x = x.reshape(*grid, x.shape[-1])
            return torch.cat([x, x], dim=2).reshape(1, -1, 1, x.shape[-1])

        return twice(cos), twice(sin)


class ModalityPatchEmbed(nn.Module):
    """Wan's patch embedding, then a learned vector per modality added to its half of the width."""

    def __init__(self, patch: nn.Conv3d, dim: int) -> None:
        super().__init__()
        self.patch = patch
        self.modality = nn.Parameter(torch.zeros(2, dim))  # zero: the pretrained RGB model is unchanged at start

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.patch(x)
        half = y.shape[-1] // 2
        emb = torch.cat([self.modality[0, :, None].expand(-1, half), self.modality[1, :, None].expand(-1, half)], -1)
        return y + emb[None, :, None, None, :]


def make_backbone(cfg: VideoModelConfig):
    """The plain (RGB-only) Wan transformer: what stage 1 pretrains and JointVideoDiT then wraps."""
    from diffusers import WanTransformer3DModel

    return WanTransformer3DModel(
        patch_size=(1, 2, 2), num_attention_heads=cfg.heads, attention_head_dim=cfg.head_dim,
        in_channels=cfg.latent_channels, out_channels=cfg.latent_channels, text_dim=cfg.text_dim,
        freq_dim=cfg.freq_dim, ffn_dim=cfg.ffn_dim, num_layers=cfg.layers)


class JointVideoDiT(nn.Module):
    def __init__(self, cfg: VideoModelConfig, transformer=None) -> None:
        super().__init__()
        self.cfg = cfg
        self.transformer = transformer or make_backbone(cfg)
        t = self.transformer
        t.rope = SameRoPE(t.rope)
        t.patch_embedding = ModalityPatchEmbed(t.patch_embedding, cfg.heads * cfg.head_dim)

    @classmethod
    def from_pretrained(cls, path: str, cfg: VideoModelConfig, subfolder: str | None = "transformer") -> "JointVideoDiT":
        from diffusers import WanTransformer3DModel

        return cls(cfg, WanTransformer3DModel.from_pretrained(path, subfolder=subfolder))

    def forward(self, z_rgb: torch.Tensor, z_xyz: torch.Tensor, t_frames: torch.Tensor, text: torch.Tensor,
                t_xyz: torch.Tensor | None = None):
        """z_*: (B, C, F, h, w) latents; t_frames: (B, F) noise levels in [0, 1000] per latent frame;
        text: (B, L, text_dim); t_xyz: the XYZ half's own levels (B, F) where they differ (a generated
        first XYZ frame beside a given first RGB one), else None. Returns the predicted velocities."""
        x = torch.cat([z_rgb, z_xyz], dim=-1)
        b, _, f, h, w = x.shape
        p_t, p_h, p_w = self.transformer.config.patch_size
        tokens_per_frame = (h // p_h) * (w // p_w)
        if t_xyz is None:
            timestep = t_frames.repeat_interleave(tokens_per_frame, dim=1)  # per-token levels (Diffusion Forcing)
        else:  # tokens run row by row over the joint width: each row's first half RGB, second half XYZ
            half = (w // p_w) // 2
            rows = torch.cat([t_frames[..., None].expand(b, f, half), t_xyz[..., None].expand(b, f, half)], -1)
            timestep = rows[:, :, None, :].expand(b, f, h // p_h, 2 * half).reshape(b, -1)
        out = self.transformer(x, timestep=timestep, encoder_hidden_states=text, return_dict=False)[0]
        return out[..., : z_rgb.shape[-1]], out[..., z_rgb.shape[-1]:]


class ChannelJointDiT(nn.Module):
    """RGB and XYZ latents joined along channels (one token per place holds both, 2C channels in and out):
    the layout of RGB-D video models such as TesserAct, against JointVideoDiT's width concatenation.
    The same call as JointVideoDiT, so the losses and samplers serve both; both halves share one noise
    level per token, so a first XYZ frame cannot be generated beside a given first RGB frame."""

    def __init__(self, cfg: VideoModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.transformer = make_backbone(dataclasses.replace(cfg, latent_channels=2 * cfg.latent_channels))

    def forward(self, z_rgb: torch.Tensor, z_xyz: torch.Tensor, t_frames: torch.Tensor, text: torch.Tensor,
                t_xyz: torch.Tensor | None = None):
        if t_xyz is not None:
            raise ValueError("ChannelJointDiT: one token holds both modalities, so they share one noise level; "
                             "generate the first XYZ frame with the width layout, or give it (first_xyz 'given')")
        x = torch.cat([z_rgb, z_xyz], dim=1)
        b, _, f, h, w = x.shape
        p_t, p_h, p_w = self.transformer.config.patch_size
        timestep = t_frames.repeat_interleave((h // p_h) * (w // p_w), dim=1)
        out = self.transformer(x, timestep=timestep, encoder_hidden_states=text, return_dict=False)[0]
        c = z_rgb.shape[1]
        return out[:, :c], out[:, c:]


def diffusion_forcing_levels(b: int, f: int, p_clean_history: float, gen: torch.Generator,
                             p_single_history: float = 0.0):
    """Per-frame noise levels tau in [0, 1] (B, F) and the history mask: a random split into history
    (at least one frame; the first alone with p_single_history) and future, the history with its own
    level (clean with p_clean_history)."""
    hist = torch.randint(1, f, (b,), generator=gen)
    if p_single_history > 0:  # no extra draw otherwise: the same stream as before the option
        hist = torch.where(torch.rand(b, generator=gen) < p_single_history, 1, hist)
    is_hist = torch.arange(f)[None] < hist[:, None]
    tau_future = torch.rand(b, 1, generator=gen)
    tau_hist = torch.rand(b, 1, generator=gen) * (torch.rand(b, 1, generator=gen) >= p_clean_history)
    return torch.where(is_hist, tau_hist, tau_future), is_hist


def _future_mse(v: torch.Tensor, target: torch.Tensor, is_hist: torch.Tensor) -> torch.Tensor:
    err = (v - target) ** 2
    future = (~is_hist)[:, None, :, None, None].float()
    return (err * future).sum() / (future.sum() * err.shape[1] * err.shape[3] * err.shape[4])


def flow_matching_loss(model: JointVideoDiT, z_rgb: torch.Tensor, z_xyz: torch.Tensor, text: torch.Tensor,
                       gen: torch.Generator, xyz_first_generated: bool = False) -> torch.Tensor:
    """Flow matching with a Diffusion-Forcing history/future split over latent frames. With
    `xyz_first_generated`, the first XYZ frame is never history: noised at the future's level and in
    the loss, so the model learns to generate it from the first RGB frame (the paper's input)."""
    b, _, f = z_rgb.shape[:3]
    z = torch.cat([z_rgb, z_xyz], dim=-1)
    tau, is_hist = diffusion_forcing_levels(b, f, model.cfg.p_clean_history, gen, model.cfg.p_single_history)
    # Drawn on the (CPU) generator, then moved: the same draws on every device.
    tau, is_hist = tau.to(z.device), is_hist.to(z.device)
    eps = torch.randn(z.shape, generator=gen).to(z.device)
    w = z_rgb.shape[-1]
    if xyz_first_generated:
        return _generated_first_loss(model, z, eps, tau, is_hist, w, text)
    tt = tau[:, None, :, None, None]
    noisy = (1 - tt) * z + tt * eps
    out = torch.cat(model(noisy[..., :w], noisy[..., w:], tau * 1000, text), dim=-1)
    return _prediction_loss(out, noisy, tau, z, eps, is_hist, model.cfg.prediction)


def _generated_first_loss(model: JointVideoDiT, z, eps, tau, is_hist, w: int, text) -> torch.Tensor:
    """flow_matching_loss with the XYZ half's frame 0 at the future's level (the last frame's: the
    history is never every frame) and counted as future."""
    tau_xyz, hist_xyz = tau.clone(), is_hist.clone()
    tau_xyz[:, 0], hist_xyz[:, 0] = tau[:, -1], False
    halves = [(z[..., :w], eps[..., :w], tau, is_hist), (z[..., w:], eps[..., w:], tau_xyz, hist_xyz)]
    noisy = [(1 - t[:, None, :, None, None]) * zz + t[:, None, :, None, None] * e for zz, e, t, _ in halves]
    outs = model(noisy[0], noisy[1], tau * 1000, text, t_xyz=tau_xyz * 1000)
    total, count = 0.0, 0.0
    for out, nz, (zz, e, t, hist) in zip(outs, noisy, halves):
        pred, target = (out, zz) if model.cfg.prediction == "sample" else \
            (velocity(out, nz, t, model.cfg.prediction), e - zz)
        future = (~hist)[:, None, :, None, None].float()
        total = total + (((pred - target) ** 2) * future).sum()
        count = count + future.sum() * pred.shape[1] * pred.shape[3] * pred.shape[4]
    return total / count


def _prediction_loss(out, noisy, tau, z, eps, is_hist, prediction: str) -> torch.Tensor:
    """The future frames' error: of the velocity (eps - z) for a velocity model, of the clean latent for
    a "sample" one. Why not JiT's velocity loss there: its 1 / tau weights the error of nearly clean
    frames up to 400-fold, and the tiny DiT's stage 2 did not learn under it (held-out Lift: loss 5.15
    -> 5.17 in 1600 steps; on the clean latent 0.25 -> 0.15)."""
    if prediction == "sample":
        return _future_mse(out, z, is_hist)
    return _future_mse(velocity(out, noisy, tau, prediction), eps - z, is_hist)


def rgb_flow_matching_loss(backbone, z: torch.Tensor, text: torch.Tensor, gen: torch.Generator,
                           p_clean_history: float = 0.5, prediction: str = "velocity",
                           p_single_history: float = 0.0) -> torch.Tensor:
    """Stage 1 (standing in for LVP's video pretraining): the same objective on RGB latents alone,
    through the plain backbone."""
    b, _, f, h, w = z.shape
    tau, is_hist = diffusion_forcing_levels(b, f, p_clean_history, gen, p_single_history)
    tau, is_hist = tau.to(z.device), is_hist.to(z.device)
    eps = torch.randn(z.shape, generator=gen).to(z.device)
    tt = tau[:, None, :, None, None]
    p_t, p_h, p_w = backbone.config.patch_size
    timestep = (tau * 1000).repeat_interleave((h // p_h) * (w // p_w), dim=1)
    noisy = (1 - tt) * z + tt * eps
    out = backbone(noisy, timestep=timestep, encoder_hidden_states=text, return_dict=False)[0]
    return _prediction_loss(out, noisy, tau, z, eps, is_hist, prediction)


def add_lora(model: JointVideoDiT, rank: int = 128, alpha: int = 64, dropout: float = 0.0) -> list[str]:
    """Stage 2 of the paper: freeze the (RGB-pretrained) backbone and fine-tune LoRA adapters on its
    attention and feed-forward projections (peft). The modality embedding trains too: it is new.
    Returns the names of the trainable parameters. Paper: rank 128, alpha 64, dropout 0."""
    from peft import LoraConfig

    t = model.transformer
    t.requires_grad_(False)
    t.add_adapter(LoraConfig(r=rank, lora_alpha=alpha, lora_dropout=dropout, init_lora_weights=True,
                             target_modules=["to_q", "to_k", "to_v", "to_out.0", "ffn.net.0.proj", "ffn.net.2"]))
    t.patch_embedding.modality.requires_grad_(True)
    return [n for n, p in model.named_parameters() if p.requires_grad]


@torch.no_grad()
def sample_joint(model: JointVideoDiT, first_rgb: torch.Tensor, first_xyz: torch.Tensor | None, frames: int,
                 text: torch.Tensor, null_text: torch.Tensor, steps: int = 40, cfg_scale: float = 2.5,
                 flow_shift: float = 3.0, gen: torch.Generator | None = None):
    """first_xyz None: the first XYZ frame is generated with the rest, from the first RGB frame alone
    (sample_from_image); else both first frames are kept clean as history."""
    if first_xyz is None:
        return _sample_from_image(model, first_rgb, frames, text, null_text, steps, cfg_scale, flow_shift, gen)
    return _sample_from_both(model, first_rgb, first_xyz, frames, text, null_text, steps, cfg_scale, flow_shift,
                             gen)


def _scheduler(steps: int, flow_shift: float):
    from diffusers import UniPCMultistepScheduler

    sched = UniPCMultistepScheduler(num_train_timesteps=1000, prediction_type="flow_prediction",
                                    use_flow_sigmas=True, flow_shift=flow_shift)
    sched.set_timesteps(steps)
    return sched


def _sample_from_image(model: JointVideoDiT, first_rgb, frames, text, null_text, steps, cfg_scale, flow_shift, gen):
    b, c, _, h, w = first_rgb.shape
    sched = _scheduler(steps, flow_shift)
    x = torch.randn((b, c, frames, h, 2 * w), generator=gen).to(first_rgb.device)
    x[:, :, :1, :, :w] = first_rgb
    pred = model.cfg.prediction
    guided = cfg_scale != 1.0  # at scale 1 the guided velocity is the text branch's: skip the null one
    k = 2 if guided else 1  # the text and null branches in one batch
    for t in sched.timesteps:
        lv_xyz = torch.full((k * b, frames), float(t), device=x.device)
        lv_rgb = lv_xyz.clone()
        lv_rgb[:, 0] = 0.0  # the given RGB frame is clean; the first XYZ frame is generated
        xx = torch.cat([x] * k)
        o_rgb, o_xyz = model(xx[..., :w], xx[..., w:], lv_rgb, torch.cat([text, null_text][:k]), t_xyz=lv_xyz)
        v = torch.cat([velocity(o_rgb, xx[..., :w], lv_rgb / 1000, pred),
                       velocity(o_xyz, xx[..., w:], lv_xyz / 1000, pred)], dim=-1)
        if guided:
            v = v[b:] + cfg_scale * (v[:b] - v[b:])
        x = sched.step(v, t, x).prev_sample
        x[:, :, :1, :, :w] = first_rgb
    return x[..., :w], x[..., w:]


def _sample_from_both(model: JointVideoDiT, first_rgb: torch.Tensor, first_xyz: torch.Tensor, frames: int,
                      text: torch.Tensor, null_text: torch.Tensor, steps: int = 40, cfg_scale: float = 2.5,
                      flow_shift: float = 3.0, gen: torch.Generator | None = None):
    """Roll out `frames` latent frames from the observed first one (kept clean as history), with
    diffusers' UniPC scheduler in flow-prediction mode and classifier-free guidance on the text
    (paper: 40 steps, CFG 2.5). first_*: (B, C, 1, h, w). Returns (z_rgb, z_xyz), (B, C, frames, h, w)."""
    sched = _scheduler(steps, flow_shift)
    b, c, _, h, w = first_rgb.shape
    first = torch.cat([first_rgb, first_xyz], dim=-1)
    x = torch.randn((b, c, frames, h, 2 * w), generator=gen).to(first.device)
    x[:, :, :1] = first
    guided = cfg_scale != 1.0  # at scale 1 the guided velocity is the text branch's: skip the null one
    pred = model.cfg.prediction
    for t in sched.timesteps:
        levels = torch.full((b, frames), float(t), device=x.device)
        levels[:, 0] = 0.0  # the history frame is clean
        if guided:
            both = model(torch.cat([x[..., :w]] * 2), torch.cat([x[..., w:]] * 2), torch.cat([levels] * 2),
                         torch.cat([text, null_text]))
            v = velocity(torch.cat(both, dim=-1), torch.cat([x] * 2), torch.cat([levels] * 2) / 1000, pred)
            v_text, v_null = v[:b], v[b:]
            v = v_null + cfg_scale * (v_text - v_null)
        else:
            v = velocity(torch.cat(model(x[..., :w], x[..., w:], levels, text), dim=-1), x, levels / 1000, pred)
        x = sched.step(v, t, x).prev_sample
        x[:, :, :1] = first
    return x[..., :w], x[..., w:]


@torch.no_grad()
def sample_rgb(backbone, first_rgb: torch.Tensor, frames: int, text: torch.Tensor, null_text: torch.Tensor,
               steps: int = 40, cfg_scale: float = 2.5, flow_shift: float = 3.0,
               gen: torch.Generator | None = None, prediction: str = "velocity") -> torch.Tensor:
    """An RGB-only rollout through the plain backbone (what stage 1 / `rgb_flow_matching_loss` trains):
    the first latent frame kept clean as history, the rest sampled with UniPC and text CFG as in
    `sample_joint`. first_rgb (B, C, 1, h, w) -> (B, C, frames, h, w)."""
    sched = _scheduler(steps, flow_shift)
    b, c, _, h, w = first_rgb.shape
    p_t, p_h, p_w = backbone.config.patch_size
    x = torch.randn((b, c, frames, h, w), generator=gen).to(first_rgb.device)
    x[:, :, :1] = first_rgb
    guided = cfg_scale != 1.0
    k = 2 if guided else 1
    for t in sched.timesteps:
        levels = torch.full((k * b, frames), float(t), device=x.device)
        levels[:, 0] = 0.0
        timestep = levels.repeat_interleave((h // p_h) * (w // p_w), dim=1)
        xx = torch.cat([x] * k)
        out = backbone(xx, timestep=timestep, encoder_hidden_states=torch.cat([text, null_text][:k]),
                       return_dict=False)[0]
        v = velocity(out, xx, levels / 1000, prediction)
        if guided:
            v = v[b:] + cfg_scale * (v[:b] - v[b:])
        x = sched.step(v, t, x).prev_sample
        x[:, :, :1] = first_rgb
    return x
