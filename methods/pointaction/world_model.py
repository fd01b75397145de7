"""PointAction's video-to-point model end to end: codec, joint RGB-XYZ DiT, text encoder, statistics.

Training, as in the paper, in two stages on a task's demo clips (49 frames in the chunk time base,
tasks/chunks.py):
  1. the latent codec learns RGB and XYZ clips (XYZ normalised as in 4DNeX into [-1, 1] first);
  2. stage 1: the plain Wan backbone is pretrained on RGB latents alone (standing in for LVP's
     large-scale video pretraining, which cannot be had here);
  3. stage 2: the backbone is wrapped as the joint RGB | XYZ model and fine-tuned with LoRA (peft).
Latents are normalised per channel by statistics of the training set, stored with the checkpoint
together with the 4DNeX box. Text is dropped for 10 % of training clips, so classifier-free
guidance on the instruction has an unconditional branch to push against.

The light codec codes a clip *referenced to its first frame*, which a rollout is always given
exactly. RGB: frame 0 as it is, later frames as half their change from frame 0. XYZ: frame 0
normalised as in 4DNeX (the DiT's conditioning), later frames as their metric change from frame 0,
mu-law companded (`compand`: 1 mm resolution near zero, the range up to a scale fitted on the demos).
Decoding adds the changes back onto the true first frame. What does not move (the table, the floor
to the horizon, the unmoved parts of the robot) then costs the codec nothing. Why not absolute XYZ:
a simulator camera sees the floor out to ~12 m, so the 4DNeX box is ~11 m wide and a codec error of
1 % of it is 11 cm; coding absolute XYZ left every pixel 10-25 cm off, far worse than repeating the
first frame. The Wan VAE path (real checkpoints: `pretrained`) codes absolute frames, as 4DNeX does
(xyz_coding "absolute").

XYZ stays in the world frame: the simulator cameras are static, so the first camera's frame (4DNeX's
choice) is a fixed rigid transform of it, and the decoder reads world-frame points directly.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from methods.common.checkpoint import load_weights, preset, save_checkpoint
from methods.common.codec import CODEC_LOSSES, LightCodec, LightCodecConfig, WanVAECodec
from methods.common.low_precision import bf16_matmuls
from methods.pointaction.text_encoder import make_text_encoder
from methods.pointaction.video_model import (PREDICTIONS, JointVideoDiT, VideoModelConfig, add_lora,
                                             flow_matching_loss, make_backbone, rgb_flow_matching_loss,
                                             sample_joint)
from methods.pointaction.video_model import PRESETS as DIT_PRESETS
from tasks.pointmap_pipeline import XYZNorm, fit_4dnex

WM_PRESETS = {
    "tiny": dict(codec_channels=16, latent_channels=8, codec_steps=150, rgb_steps=120, joint_steps=120,
                 lora_rank=8, sample_steps=8, batch=4, lr=1e-3),
    "small": dict(codec_channels=32, latent_channels=8, codec_steps=400, rgb_steps=500, joint_steps=500,
                  lora_rank=32, sample_steps=16, batch=4, lr=5e-4),
    # The paper's fine-tune (LoRA rank 128, 40 UniPC steps, CFG 2.5); a GPU cluster's job.
    "paper": dict(codec_channels=64, latent_channels=16, codec_steps=20000, rgb_steps=20000, joint_steps=20000,
                  lora_rank=128, sample_steps=40, batch=8, lr=1e-4),
}


# How the light codec sees XYZ frames after the first (module docstring): "change" codes each axis'
# metric change from frame 0; "ray-depth" codes the log ratio of each pixel's depth along its (fixed)
# camera ray to frame 0's, so a generated point is on its ray by construction and an uncertain pixel
# blends depths geometrically (an arm that may or may not arrive in front of a floor 10 m away is
# predicted in between on a log scale, not 10 cm in front of the floor), which is what AbsRel scores.
# "log-depth" codes the log ratio of each pixel's depth to its reference's (`xyz_reference`: the clip's
# frame 0 or the demos' median scene) linearly, not companded. Why: the companders spend their precision
# on small changes, and where the arm stands in front of the floor 10 m behind it the change is the
# largest there is; there a code error of 0.01 is about a metre (change) or a third of the depth
# (ray-depth), and AbsRel charges it relative to the arm's 0.5 m. Linear in log depth, the same code
# error is the same fraction of every depth.
# "absolute" codes every frame as it is, RGB in [-1, 1] and XYZ normalised into the 4DNeX box, as 4DNeX
# feeds the Wan VAE: what a pretrained Wan VAE was trained on (the referenced codings above are the
# light codec's, which learns them here). A pretrained world model (`pretrained`) needs it.
XYZ_CODINGS = ("change", "ray-depth", "log-depth", "absolute")

# What "change" coding measures later XYZ frames from: "first", the clip's own first frame (what does
# not move costs nothing); "scene", the demos' per-pixel median first frame from their fixed camera, so
# a clip's code says where things are, not how far they moved. Why: through first-frame coding even a
# perfect recall of the training clip nearest in frame 0 is barely better than persistence (held-out
# PushCube, Chamfer-L1 0.0119 vs 0.0126): another clip's arm motion, added onto this frame 0, moves
# the wrong pixels. A generator that has learned the demos' futures only coarsely then cannot help.
XYZ_REFERENCES = ("first", "scene")

# How the DiT's latents are normalised by the training set's statistics: "channel", each channel's
# mean and spread; "position", the mean of each channel at each latent frame and place (the spread
# still per channel). Why "position": what a fixed camera shows at a place (the table there, the
# robot's start pose) is the same in every clip, and the transformer (RoPE only, no absolute
# positions) learns a per-place constant slowly: held-out Lift, the tiny DiT at 1600 + 1600 steps,
# its clean-latent guess from pure noise had squared error 0.39 on the XYZ latents, the training
# set's mean latent 0.15. Centred per position, the mean is zero, where a model starts.
LATENT_STATS = ("channel", "position")
LR_SCHEDULES = ("constant", "cosine")


def latent_statistics(z_rgb: torch.Tensor, z_xyz: torch.Tensor, kind: str) -> dict:
    """Training latents (N, C, F, h, w) -> the stats dict stored with the checkpoint (LATENT_STATS)."""
    dims = (0, 2, 3, 4)
    out = {}
    for name, z in (("rgb", z_rgb), ("xyz", z_xyz)):
        mean = z.mean(0) if kind == "position" else z.mean(dims)[:, None, None, None]
        out[f"{name}_mean"] = (mean if kind == "position" else mean.flatten()).tolist()
        out[f"{name}_std"] = (z - mean).std(dims).clamp_min(1e-3).tolist()
    return out


# What a pretrained Wan folder's parts need of the config: its VAE codes absolute frames from latents
# alone, its transformer predicts velocity.
PRETRAINED_REQUIRES = dict(xyz_coding="absolute", dit_prediction="velocity", codec_reference=False)


def save_tiny_pretrained(folder: Path, seed: int = 0) -> Path:
    """A random tiny Wan folder in diffusers' layout (transformer/, vae/), for tests and code-path checks
    only: what `pretrained` takes, a few hundred kB."""
    from diffusers import WanTransformer3DModel

    folder = Path(folder)
    torch.manual_seed(seed)
    WanVAECodec.tiny(z_dim=4).vae.save_pretrained(folder / "vae")
    WanTransformer3DModel(patch_size=(1, 2, 2), num_attention_heads=2, attention_head_dim=16, in_channels=4,
                          out_channels=4, text_dim=32, freq_dim=32, ffn_dim=64, num_layers=2).save_pretrained(
        folder / "transformer")
    return folder


def _pretrained_file(path: str, sub: str) -> Path:
    f = Path(path) / sub / "config.json"
    if not f.is_file():
        raise ValueError(f"world model pretrained {path!r}: no {sub}/config.json there; give a diffusers-format "
                         "Wan 2.1 / LVP folder (transformer/, vae/)")
    return f


def pretrained_video_config(path: str, **overrides) -> VideoModelConfig:
    """The DiT sizes of a pretrained Wan transformer (its config.json), as a VideoModelConfig."""
    c = json.loads(_pretrained_file(path, "transformer").read_text())
    if c.get("in_channels") != c.get("out_channels") or tuple(c.get("patch_size", ())) != (1, 2, 2):
        raise ValueError(f"world model pretrained {path!r}: the transformer has in_channels {c.get('in_channels')}, "
                         f"out_channels {c.get('out_channels')}, patch_size {c.get('patch_size')}; the joint model "
                         "needs a text-to-video Wan transformer (equal channels, patch (1, 2, 2))")
    return VideoModelConfig(model="pretrained", latent_channels=c["in_channels"], heads=c["num_attention_heads"],
                            head_dim=c["attention_head_dim"], layers=c["num_layers"], ffn_dim=c["ffn_dim"],
                            text_dim=c["text_dim"], freq_dim=c["freq_dim"], **overrides)


def pretrained_fingerprint(path: str) -> str:
    """Of a pretrained folder's transformer and VAE configs: what a checkpoint fine-tuned from it checks."""
    import hashlib

    text = "".join(_pretrained_file(path, sub).read_text() for sub in ("transformer", "vae"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class WorldModelConfig:
    model: str = "tiny"
    codec_channels: int = 16
    latent_channels: int = 8
    spatial_factor: int = 4  # 64 x 64 frames -> 16 x 16 latents
    codec_reference: bool = False  # the light codec decodes with the clip's first frame beside the latents
    codec_loss: str = "mse"  # the light codec's reconstruction loss: "mse" | "l1" (LightCodecConfig.loss)
    codec_train_dtype: str = "float32"  # its convolutions' precision in training (LightCodecConfig.train_dtype)
    # The DiT stages' linear and convolution layers multiply in bfloat16 while training ("float32" |
    # "bfloat16"; methods/common/low_precision.bf16_matmuls: attention, norms and the loss stay float32,
    # the weights float32). The small budget's DiT (PickCube clips, one core): stage 1 108 -> 91 ms
    # a step, stage 2 249 -> 216.
    dit_train_dtype: str = "float32"
    xyz_coding: str = "change"  # later XYZ frames as: "change" (per axis) | "ray-depth" | "log-depth" (XYZ_CODINGS)
    xyz_reference: str = "first"  # "change" / "log-depth" from: "first" (the clip's frame 0) | "scene" (XYZ_REFERENCES)
    # Generated depths inside the gap between a pixel's first-frame surface and the static background
    # behind it are put on one of the two (snap_to_background); 0: off. It trades AbsRel for Chamfer-L1
    # and no threshold wins both on PickCube (version 10's small model, held-out seeds 100500-19,
    # Chamfer-L1 / AbsRel; persistence 0.0112 / 0.199): 0.3 0.0106 / 0.221, 0.5 0.0109 / 0.214,
    # 0.8 0.0112 / 0.206, 0.95 0.0114 / 0.203, off 0.0143 / 0.220. (8 or 16 sampling steps: the same.)
    background_snap: float = 0.0
    # Later frames' points are their first frame's where the generated RGB has not changed from frame 0
    # (every channel within this fraction of full scale); 0: off (still_colour_snap).
    colour_snap: float = 0.0
    # ... and only where the generated depth is within this log ratio of the first frame's (0: no such
    # condition; still_colour_snap's max_log_depth). Off in the small budget: it lifts the log-depth codec's
    # own round trip (PickCube, seeds 100500-09, Chamfer-L1 / AbsRel 0.0075 / 0.146 -> 0.0059 / 0.071 at
    # 1.0) but not the generated clips (seeds 100500-19, 0.0106 / 0.215 -> 0.0112 / 0.222).
    colour_snap_depth: float = 0.0
    # The DiT's size preset where it differs from `model`'s ("": the same). PickCube, 20 held-out seeds,
    # Chamfer-L1 / AbsRel: the small DiT at 200 + 200 steps 0.0147 / 0.233, the tiny one at 1600 + 1600
    # (about the same CPU time) 0.0149 / 0.231; persistence 0.0121 / 0.231.
    dit: str = ""
    dit_prediction: str = "velocity"  # the DiT's output: "velocity" | "sample" (VideoModelConfig.prediction)
    latent_stats: str = "channel"  # latents centred per "channel" | per "position" (LATENT_STATS)
    codec_steps: int = 150
    rgb_steps: int = 120
    joint_steps: int = 120
    lora_rank: int = 8
    sample_steps: int = 8
    batch: int = 4
    lr: float = 1e-3
    # The DiT stages' learning rate over their steps: "constant", or "cosine" (annealed to 0 by the
    # last step, as the decoder trains). `single_history`: VideoModelConfig.p_single_history, for both
    # stages. Neither helped the small PickCube model (20 held-out seeds, Chamfer-L1; the same recipe
    # retrained scores 0.0123-0.0131, persistence 0.0121): cosine 0.0140, single_history 0.5 0.0132.
    # Nor did sampling from an exponential moving average of the stages' weights (decay ramped to 0.994
    # by step 1600; seeds 100500-19, Chamfer-L1 / AbsRel 0.0108 / 0.218, the last weights' 0.0106 / 0.221).
    lr_schedule: str = "constant"
    single_history: float = 0.0
    cfg_scale: float = 2.5
    text_dropout: float = 0.1
    text_encoder: str = "hashed"  # "umt5" with text_encoder_path: Wan's real text encoder
    text_encoder_path: str = ""
    # A diffusers-format Wan 2.1 / LVP folder (transformer/ and vae/; text_encoder/ + tokenizer/ for
    # text_encoder "umt5", which then defaults to it): the DiT starts from its transformer, whose sizes
    # come from the checkpoint (not `model` / `dit`), and the codec is its VAE, frozen (codec_* unused).
    # Stage 1 runs only if rgb_steps > 0: the checkpoint is the RGB-pretrained model (LVP's role).
    # "": everything is built and trained here.
    pretrained: str = ""

    def __post_init__(self) -> None:
        if self.xyz_coding not in XYZ_CODINGS:
            raise ValueError(f"world model xyz_coding {self.xyz_coding!r}: choose one of {list(XYZ_CODINGS)}")
        if self.xyz_reference not in XYZ_REFERENCES:
            raise ValueError(f"world model xyz_reference {self.xyz_reference!r}: choose one of {list(XYZ_REFERENCES)}")
        if self.xyz_reference == "scene" and self.xyz_coding == "ray-depth":
            raise ValueError("world model xyz_reference 'scene' needs xyz_coding 'change' or 'log-depth', "
                             "not 'ray-depth'")
        if self.dit_prediction not in PREDICTIONS:
            raise ValueError(f"world model dit_prediction {self.dit_prediction!r}: choose one of {list(PREDICTIONS)}")
        if self.latent_stats not in LATENT_STATS:
            raise ValueError(f"world model latent_stats {self.latent_stats!r}: choose one of {list(LATENT_STATS)}")
        if self.codec_loss not in CODEC_LOSSES:
            raise ValueError(f"world model codec_loss {self.codec_loss!r}: choose one of {sorted(CODEC_LOSSES)}")
        if self.dit and self.dit not in DIT_PRESETS:
            raise ValueError(f"world model dit {self.dit!r}: a DiT size preset, one of {sorted(DIT_PRESETS)}, "
                             "or '' for the model's own")
        if self.dit_train_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"world model dit_train_dtype {self.dit_train_dtype!r}: 'float32' or 'bfloat16'")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"world model lr_schedule {self.lr_schedule!r}: choose one of {list(LR_SCHEDULES)}")
        if not 0 <= self.single_history <= 1:
            raise ValueError(f"world model single_history {self.single_history}: a probability in [0, 1]")
        if not 0 <= self.colour_snap < 1:
            raise ValueError(f"world model colour_snap {self.colour_snap}: a fraction of the RGB range in [0, 1) "
                             "(0: off)")
        if self.colour_snap_depth < 0:
            raise ValueError(f"world model colour_snap_depth {self.colour_snap_depth}: a log depth ratio >= 0 (0: off)")
        if not 0 <= self.background_snap < 1:
            raise ValueError(f"world model background_snap {self.background_snap}: a fraction of the gap in [0, 1) "
                             "(0: off)")
        if self.pretrained:
            wrong = {k: getattr(self, k) for k, v in PRETRAINED_REQUIRES.items() if getattr(self, k) != v}
            if wrong:
                raise ValueError(f"world model pretrained {self.pretrained!r}: a Wan checkpoint's VAE codes absolute "
                                 f"frames from latents alone and its transformer predicts velocity, so set "
                                 f"xyz_coding 'absolute', dit_prediction 'velocity', codec_reference false "
                                 f"(given: {wrong})")

    @classmethod
    def preset(cls, model: str, **overrides) -> "WorldModelConfig":
        return preset(cls, WM_PRESETS, model, **overrides)

    def video(self) -> VideoModelConfig:
        if self.pretrained:
            return pretrained_video_config(self.pretrained, prediction=self.dit_prediction,
                                           p_single_history=self.single_history)
        return VideoModelConfig.preset(self.dit or self.model, latent_channels=self.latent_channels,
                                       prediction=self.dit_prediction, p_single_history=self.single_history)

    def codec(self) -> LightCodecConfig:
        return LightCodecConfig(channels=self.codec_channels, latent_channels=self.latent_channels,
                                spatial_factor=self.spatial_factor, reference=self.codec_reference,
                                loss=self.codec_loss, train_dtype=self.codec_train_dtype)


def _video(x: np.ndarray) -> torch.Tensor:
    """(N, T, H, W, 3) -> (N, 3, T, H, W) float32."""
    return torch.as_tensor(np.asarray(x, np.float32)).permute(0, 4, 1, 2, 3).contiguous()


def rgb_to_unit(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb, np.float32) / 127.5 - 1.0


def referenced(video: torch.Tensor) -> torch.Tensor:
    """(N, 3, T, H, W) in [-1, 1] -> frame 0 unchanged, later frames as half their change from frame 0
    (halved so a change from -1 to 1 still fits the codec's [-1, 1] output)."""
    out = video.clone()
    out[:, :, 1:] = (video[:, :, 1:] - video[:, :, :1]) / 2
    return out


def unreferenced(coded: torch.Tensor, first: torch.Tensor) -> torch.Tensor:
    """Inverse of `referenced`, given the true first frame (N, 3, 1, H, W): frame 0 is `first` itself."""
    return torch.cat([first, first + 2 * coded[:, :, 1:]], dim=2)


# Changes of XYZ are coded by mu-law companding: resolution CHANGE_RESOLUTION (metres) near zero, so
# what does not move survives any codec error, and still the full range (a pixel that leaves the
# arm for the floor 10 m behind) without clipping. Relative precision is what remains for motion.
CHANGE_RESOLUTION = 1e-3


def fit_motion_scale(xyz: np.ndarray, pct: float = 99.9) -> float:
    """Metres that map to 1 in the coded XYZ changes: a high percentile of the per-axis change of the
    points that move at all (most pixels do not; the few above it are clipped)."""
    return moving_scale(np.asarray(xyz[:, 1:], np.float32) - np.asarray(xyz[:, :1], np.float32), pct)


def moving_scale(change: np.ndarray, pct: float = 99.9) -> float:
    """A high percentile of |change| over the entries that change at all (at least 0.01)."""
    change = np.abs(change)
    moving = change[np.isfinite(change) & (change > 1e-4)]
    return float(max(np.percentile(moving, pct), 0.01)) if moving.size else 0.01


def compand(change: np.ndarray, scale: float) -> np.ndarray:
    """Metric change -> [-1, 1]: sign * log(1 + |d| / r) / log(1 + scale / r), r = CHANGE_RESOLUTION."""
    r = CHANGE_RESOLUTION
    y = np.sign(change) * np.log1p(np.abs(change) / r) / np.log1p(scale / r)
    return np.clip(y, -1.0, 1.0).astype(np.float32)


def expand(coded: np.ndarray, scale: float) -> np.ndarray:
    """Inverse of `compand`."""
    r = CHANGE_RESOLUTION
    y = np.clip(coded, -1.0, 1.0)
    return (np.sign(y) * r * np.expm1(np.abs(y) * np.log1p(scale / r))).astype(np.float32)


def log_depth_ratio(xyz: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(N, T, H, W, 3) world points -> (N, T-1, H, W) log(depth_t / depth_0) of each pixel along its ray
    from the camera centre `origin`; 0 where either frame has no depth return."""
    d = np.linalg.norm(np.asarray(xyz, np.float64) - np.asarray(origin, np.float64), axis=-1)
    return safe_log_ratio(d[:, 1:], d[:, :1])


def safe_log_ratio(depth: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """log(depth / reference) as float32, 0 where either has no depth return (NaN, 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.log(depth / reference)
    return np.where(np.isfinite(ratio), ratio, 0.0).astype(np.float32)


def fixed_camera_origin(cam2worlds: np.ndarray, need: str = "xyz_coding 'ray-depth'",
                        instead: str = "xyz_coding 'change'") -> np.ndarray:
    """The one camera centre of clips from a fixed camera, (N, 4, 4) -> (3,); what `need`s it (ray-depth
    coding, the scene reference) is named in the error, with the option to use `instead`."""
    origins = np.asarray(cam2worlds, np.float64)[:, :3, 3]
    if np.abs(origins - origins[0]).max() > 1e-4:
        raise ValueError(f"world model {need} needs one fixed camera, but the demo clips' camera centres differ "
                         f"by up to {np.abs(origins - origins[0]).max():.3g} m; use {instead}")
    return origins[0]


def camera_rays(camera, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A fixed camera's centre (3,) and each pixel's unit viewing ray (H, W, 3), world frame."""
    from tasks.pointmaps import depth_to_xyz

    origin = np.asarray(camera.cam2world, np.float64)[:3, 3]
    ray = depth_to_xyz(np.ones(shape, np.float32), camera) - origin
    return origin, (ray / np.linalg.norm(ray, axis=-1, keepdims=True)).astype(np.float64)


def onto_rays(xyz: np.ndarray, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """(..., H, W, 3) points -> the nearest point on each pixel's viewing ray (at least 1 cm in front).
    Whatever a fixed camera's pixel sees lies on that pixel's ray, so this removes only error: the
    component of a predicted point's error across the ray (a blurred depth edge otherwise puts points
    in mid-air between the arm and the floor, off every line of sight)."""
    t = np.maximum(((xyz - origin) * rays).sum(-1, keepdims=True), 0.01)
    return (origin + t * rays).astype(np.float32)


# A pixel counts as having something in front of its background where the two are this far apart (m).
MIN_GAP = 0.05


def static_background(xyz: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(N, T, H, W, 3) world points of one fixed camera's clips -> (H, W) the farthest depth each pixel
    shows along its ray in any frame: the static scene (table, floor) behind whatever moves over it.
    0 where a pixel never has a depth return."""
    far = np.full(np.shape(xyz)[2:4], -np.inf)
    for clip in xyz:  # a clip at a time: the whole set in float64 would be GBs at larger sizes
        d = np.linalg.norm(np.asarray(clip, np.float64) - np.asarray(origin, np.float64), axis=-1)
        far = np.maximum(far, np.where(np.isfinite(d), d, -np.inf).max(axis=0))
    return np.where(np.isfinite(far), far, 0.0).astype(np.float32)


def snap_to_background(later: np.ndarray, first: np.ndarray, origin: np.ndarray, rays: np.ndarray,
                       background: np.ndarray, threshold: float) -> np.ndarray:
    """Generated points (N, T, H, W, 3) on their rays -> the same, with depths that fall inside the gap
    between the pixel's first-frame surface `first` (N, 1, H, W, 3) and its static `background` (H, W)
    put on a surface: beyond `threshold` of the gap onto the background (what was in front moved away),
    beyond a third of it back onto the first frame's surface, nearer than that left as generated (a
    small motion of the surface itself).
    Why: a codec or model unsure whether the arm left a pixel predicts a depth in between, a point in
    mid-air where nothing is; Chamfer distance charges it the whole way to the nearest surface. Held-out
    PickCube demo clips, codec round trip, Chamfer-L1 / AbsRel: 0.0161 / 0.165 -> 0.0089 / 0.159
    (persistence 0.0118 / 0.191)."""
    d0 = np.linalg.norm(first - origin, axis=-1)
    dp = np.linalg.norm(later - origin, axis=-1)
    gap = background - d0
    frac = (dp - d0) / np.where(gap > MIN_GAP, gap, np.inf)
    depth = np.where(frac > threshold, background, np.where(frac > threshold / 3, d0, dp))
    return (origin + depth[..., None] * rays).astype(np.float32)


def still_colour_snap(later: np.ndarray, first: np.ndarray, rgb: np.ndarray, threshold: float,
                      origin: np.ndarray | None = None, max_log_depth: float = 0.0) -> np.ndarray:
    """Generated points (N, T-1, H, W, 3) -> the same, with the first frame's point `first` (N, 1, H, W, 3)
    wherever the generated colour of that pixel (rgb (N, T, H, W, 3) uint8, frame 0 the given one) is
    within `threshold` of full scale of frame 0's on every channel.
    Why: what keeps its colour has (almost always) not moved, and the generator's colour is sharper than
    its XYZ, whose coarse latent leaves a centimetre or two of error on what stands still (PickCube, the
    small model, 8 held-out clips: 2.1 cm mean on unmoved pixels, its codec's round trip 1.0 cm). A moving
    surface of one colour is the exception it gets wrong, so AbsRel can lose while Chamfer-L1 gains
    (version 9's small models, held-out seeds 100500-19, threshold 0.15: Chamfer-L1 better on all three
    tasks, AbsRel on Lift 0.042 -> 0.054, on PickCube 0.238 -> 0.218; method.py's BUDGETS has the rest).
    With `max_log_depth` > 0 (and the camera centre `origin`) a pixel is also left as generated where its
    generated depth is more than that log ratio from the first frame's: PickCube's grey arm rises in front
    of the far floor, grey too at 64 x 64, and the colour alone would put the floor 10 m behind back."""
    diff = np.abs(rgb[:, 1:].astype(np.int16) - rgb[:, :1].astype(np.int16)).max(-1)
    still = diff < threshold * 255
    if max_log_depth > 0:
        if origin is None:
            raise ValueError("still_colour_snap with max_log_depth needs the camera centre: pass origin=")
        d0 = np.maximum(np.linalg.norm(first - origin, axis=-1), 1e-3)
        d = np.maximum(np.linalg.norm(later - origin, axis=-1), 1e-3)
        still &= np.abs(np.log(d / d0)) < max_log_depth
    return np.where(still[..., None], first, later).astype(np.float32)


class PointWorldModel:
    """Generates a 49-frame RGB + world-frame XYZ clip from the first observation and the instruction."""

    name = "PointAction video-to-point model (tiny Wan-architecture DiT trained here; stand-in for LVP / Wan 2.1 14B)"

    def __init__(self, cfg: WorldModelConfig = WorldModelConfig()) -> None:
        self.cfg = cfg
        vcfg = cfg.video()
        if cfg.pretrained:
            self.codec = WanVAECodec.from_pretrained(cfg.pretrained)
            if self.codec.latent_channels != vcfg.latent_channels:
                raise ValueError(f"world model pretrained {cfg.pretrained!r}: its VAE has {self.codec.latent_channels} "
                                 f"latent channels, its transformer {vcfg.latent_channels}")
            self.dit = JointVideoDiT.from_pretrained(cfg.pretrained, vcfg)
        else:
            self.codec = LightCodec(cfg.codec())
            self.dit = JointVideoDiT(vcfg, make_backbone(vcfg))
        text_path = cfg.text_encoder_path or (cfg.pretrained if cfg.text_encoder == "umt5" else "")
        self.text = make_text_encoder(cfg.text_encoder, vcfg.text_dim, text_path or None)
        self.xyz_norm: XYZNorm | None = None
        c = self.codec.latent_channels
        self.stats = {"rgb_mean": [0.0] * c, "rgb_std": [1.0] * c, "xyz_mean": [0.0] * c, "xyz_std": [1.0] * c}
        self.lora = False
        self.motion_scale = 0.01  # the largest coded XYZ change (fit_motion_scale): metres, or log depth ratio
        self.origin: np.ndarray | None = None  # ray-depth coding: the fixed camera's centre, world frame
        # The demos' static background depth (H, W) and the fixed camera centre it was seen from; None
        # where the demos' camera moved (or fit had no camera poses): then nothing is snapped.
        self.background: np.ndarray | None = None
        self.background_origin: np.ndarray | None = None
        self.scene: np.ndarray | None = None  # xyz_reference "scene": the demos' median first frame (H, W, 3)

    @property
    def device(self) -> torch.device:
        return next(self.dit.parameters()).device

    def to(self, device: torch.device) -> "PointWorldModel":
        """The codec and the DiT onto `device` (numpy in, numpy out either way)."""
        self.codec.to(device)
        self.dit.to(device)
        return self

    def _adapters(self) -> dict[str, torch.Tensor]:
        """What stage 2 trains: the LoRA adapters and the modality embedding."""
        return {n: p for n, p in self.dit.named_parameters() if "lora_" in n or n.endswith(".modality")}

    def _load_adapters(self, path: Path) -> None:
        from safetensors.torch import load_file

        state, want = load_file(str(path)), self._adapters()
        problems = [f"missing {n}" for n in sorted(set(want) - set(state))]
        problems += [f"unexpected {n}" for n in sorted(set(state) - set(want))]
        problems += [f"{n}: checkpoint {tuple(state[n].shape)} vs model {tuple(p.shape)}"
                     for n, p in want.items() if n in state and state[n].shape != p.shape]
        if problems:
            raise ValueError(f"{path}: adapters do not match the model: " + "; ".join(problems))
        with torch.no_grad():
            for n, p in want.items():
                p.copy_(state[n])

    # -- latents ---------------------------------------------------------------------------
    def _norm_xyz(self, xyz: np.ndarray) -> np.ndarray:
        # Pixels without a depth return are NaN in the pointmap; the codec gets the box centre there.
        return np.nan_to_num(self.xyz_norm.apply(xyz), nan=0.0)

    def _stat(self, name: str, z: torch.Tensor) -> torch.Tensor:
        """A latent statistic broadcastable onto latents z (N, C, F, h, w): per channel, or (latent_stats
        "position") per channel, latent frame and place for the first F frames."""
        t = torch.tensor(self.stats[name], dtype=torch.float32, device=z.device)
        if t.ndim == 1:
            return t[None, :, None, None, None]
        if t.shape[1] < z.shape[2] or t.shape[2:] != z.shape[3:]:
            raise ValueError(f"world model latent_stats 'position': its statistics cover {t.shape[1]} latent frames "
                             f"of {tuple(t.shape[2:])}, the latents are {z.shape[2]} of {tuple(z.shape[3:])}; "
                             "generate at most the demos' clip length at their image size")
        return t[None, :, : z.shape[2]]

    def _first_xyz(self, xyz0: np.ndarray) -> np.ndarray:
        """Pixels of the given first frame without a depth return take the 4DNeX box centre."""
        return np.where(np.isfinite(xyz0), xyz0, self.xyz_norm.centre).astype(np.float32)

    def _reference(self, first: np.ndarray) -> np.ndarray:
        """What later frames' changes are measured from, (N, 1, H, W, 3), given the clips' first frames."""
        if self.cfg.xyz_reference == "first":
            return first
        if self.scene is None or self.scene.shape != first.shape[2:]:
            have = None if self.scene is None else self.scene.shape
            raise ValueError(f"world model xyz_reference 'scene': its scene is {have}, the frames are "
                             f"{first.shape[2:]}; generate at the demos' image size")
        return np.broadcast_to(self.scene, first.shape)

    def _coded(self, rgb: np.ndarray, xyz: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, T, H, W, 3) uint8 RGB and world XYZ -> (N, 3, T, H, W) each as the codec sees them."""
        xyz = np.asarray(xyz, np.float32)
        if self.cfg.xyz_coding == "absolute":
            return _video(rgb_to_unit(rgb)), _video(self._norm_xyz(xyz))
        rgb_c = referenced(_video(rgb_to_unit(rgb)))
        if self.cfg.xyz_coding == "ray-depth":
            # One channel of information; repeated on the codec's three (its XYZ path is 3-channel for the
            # absolute first frame and the Wan VAE), and the three decoded copies are averaged.
            change = np.repeat(compand(log_depth_ratio(xyz, self.origin), self.motion_scale)[..., None], 3, -1)
        elif self.cfg.xyz_coding == "log-depth":
            ratio = self._log_depth_to_reference(xyz[:, 1:], xyz[:, :1])
            change = np.repeat(np.clip(ratio / self.motion_scale, -1.0, 1.0)[..., None], 3, -1).astype(np.float32)
        else:
            change = compand(np.nan_to_num(xyz[:, 1:] - self._reference(xyz[:, :1]), nan=0.0), self.motion_scale)
        xyz_c = torch.cat([_video(self._norm_xyz(xyz[:, :1])), _video(change)], dim=2)
        return rgb_c, xyz_c

    def _log_depth_to_reference(self, later: np.ndarray, first: np.ndarray) -> np.ndarray:
        """log(depth / reference depth) along each pixel's ray from the fixed camera centre, (N, T, H, W);
        0 where either has no depth return."""
        ref = np.linalg.norm(np.asarray(self._reference(first), np.float64) - self.origin, axis=-1)
        return safe_log_ratio(np.linalg.norm(np.asarray(later, np.float64) - self.origin, axis=-1), ref)

    @torch.no_grad()
    def encode(self, rgb: np.ndarray, xyz: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, T, H, W, 3) uint8 RGB and world XYZ -> normalised latents (N, C, F, h, w) each."""
        rgb_c, xyz_c = self._coded(rgb, xyz)
        z_rgb, z_xyz = self.codec.encode(rgb_c.to(self.device)), self.codec.encode(xyz_c.to(self.device))
        return ((z_rgb - self._stat("rgb_mean", z_rgb)) / self._stat("rgb_std", z_rgb),
                (z_xyz - self._stat("xyz_mean", z_xyz)) / self._stat("xyz_std", z_xyz))

    @torch.no_grad()
    def decode(self, z_rgb: torch.Tensor, z_xyz: torch.Tensor, rgb0: np.ndarray, xyz0: np.ndarray,
               camera=None) -> tuple[np.ndarray, np.ndarray]:
        """Latents + the clip's true first frames (N, H, W, 3) -> (N, T, H, W, 3) uint8 RGB and world XYZ.
        With the (fixed) `camera`, later frames' points are put onto their pixels' viewing rays."""
        first_rgb = _video(rgb_to_unit(rgb0[:, None]))
        first = self._first_xyz(np.asarray(xyz0, np.float32))[:, None]
        dev = self.device
        ref_rgb, ref_xyz = ((first_rgb[:, :, 0].to(dev), _video(self._norm_xyz(first))[:, :, 0].to(dev))
                            if self.cfg.codec_reference else (None, None))
        z_rgb, z_xyz = z_rgb.to(dev), z_xyz.to(dev)
        rgb = self.codec.decode(z_rgb * self._stat("rgb_std", z_rgb) + self._stat("rgb_mean", z_rgb), ref_rgb).cpu()
        absolute = self.cfg.xyz_coding == "absolute"
        # Frame 0 is the given one exactly, however it is coded (the rollout was conditioned on it).
        rgb = torch.cat([first_rgb, rgb[:, :, 1:]], dim=2) if absolute else unreferenced(rgb, first_rgb)
        rgb = ((rgb.permute(0, 2, 3, 4, 1).numpy() + 1) * 127.5).clip(0, 255).round().astype(np.uint8)
        z_xyz = z_xyz * self._stat("xyz_std", z_xyz) + self._stat("xyz_mean", z_xyz)
        change = self.codec.decode(z_xyz, ref_xyz)[:, :, 1:].cpu()
        change = change.permute(0, 2, 3, 4, 1).numpy()
        shape = change.shape[2:4]
        origin, rays = camera_rays(camera, shape) if camera is not None else (None, None)
        if absolute:  # "change" holds the later frames themselves, 4DNeX-normalised
            later = self.xyz_norm.invert(change)
            if camera is not None:
                later = onto_rays(later, origin, rays)
        elif self.cfg.xyz_coding == "ray-depth":
            if camera is None:
                raise ValueError("world model with xyz_coding 'ray-depth' decodes along the camera's rays: "
                                 "pass camera= (the observation's CameraSpec)")
            depth0 = np.linalg.norm(first - origin, axis=-1, keepdims=True)
            depth = depth0 * np.exp(expand(change.mean(-1, keepdims=True), self.motion_scale))
            later = (origin + depth * rays).astype(np.float32)
        elif self.cfg.xyz_coding == "log-depth":
            if camera is None:
                raise ValueError("world model with xyz_coding 'log-depth' decodes along the camera's rays: "
                                 "pass camera= (the observation's CameraSpec)")
            ref = np.linalg.norm(self._reference(first) - origin, axis=-1, keepdims=True)
            depth = ref * np.exp(self.motion_scale * change.mean(-1, keepdims=True))
            later = (origin + depth * rays).astype(np.float32)
        else:
            later = self._reference(first) + expand(change, self.motion_scale)
            if camera is not None:
                later = onto_rays(later, origin, rays)
        if camera is not None and self._snaps(camera, shape):
            later = snap_to_background(later, first, origin, rays, self.background, self.cfg.background_snap)
        if self.cfg.colour_snap > 0:
            if self.cfg.colour_snap_depth > 0 and camera is None:
                raise ValueError("world model colour_snap_depth compares depths along the camera's rays: pass camera=")
            later = still_colour_snap(later, first, rgb, self.cfg.colour_snap, origin, self.cfg.colour_snap_depth)
        return rgb, np.concatenate([first, later], axis=1).astype(np.float32)

    def _snaps(self, camera, shape: tuple[int, int]) -> bool:
        """Snap onto the background only from the camera it was measured from (within 1 cm), at its size."""
        if self.background is None or self.cfg.background_snap == 0 or self.background.shape != tuple(shape):
            return False
        centre = np.asarray(camera.cam2world, np.float64)[:3, 3]
        return bool(np.abs(centre - self.background_origin).max() < 0.01)

    def _median_scene(self, xyz: np.ndarray, cam2world: np.ndarray | None) -> np.ndarray:
        """xyz_reference 'scene': the clips' per-pixel median first frame (H, W, 3), from one fixed camera."""
        if cam2world is None:
            raise ValueError("world model xyz_reference 'scene' needs the clips' camera poses: fit(..., cam2world=)")
        fixed_camera_origin(cam2world, "xyz_reference 'scene'", "xyz_reference 'first'")
        with np.errstate(all="ignore"):  # a pixel without a depth return in every demo: the box centre
            return self._first_xyz(np.nanmedian(np.asarray(xyz[:, 0], np.float32), axis=0))

    # -- training --------------------------------------------------------------------------
    def fit(self, rgb: np.ndarray, xyz: np.ndarray, instructions: list[str], seed: int = 0, log=print,
            cam2world: np.ndarray | None = None) -> dict:
        """rgb, xyz: (N, T, H, W, 3) demo clips; instructions: one per clip; cam2world (N, 4, 4): each clip's
        camera pose (ray-depth coding needs it; a fixed one gives the static background). Trains on the
        model's device (`to`). Returns timings (s) and losses."""
        cfg, out, dev = self.cfg, {}, self.device
        gen = torch.Generator().manual_seed(seed)
        torch.manual_seed(seed)
        self.xyz_norm = fit_4dnex(xyz)
        t0 = time.perf_counter()
        # Codec on 9-frame windows (its receptive field is one latent frame, so windows suffice).
        if cfg.xyz_coding == "ray-depth":
            if cam2world is None:
                raise ValueError("world model xyz_coding 'ray-depth': fit needs cam2world= (the clips' camera poses)")
            self.origin = fixed_camera_origin(cam2world)
            self.motion_scale = moving_scale(log_depth_ratio(xyz, self.origin))
        elif cfg.xyz_coding == "absolute":
            self.scene, self.motion_scale = None, 1.0  # nothing is coded relative to anything
        elif cfg.xyz_coding == "log-depth":
            if cam2world is None:
                raise ValueError("world model xyz_coding 'log-depth': fit needs cam2world= (the clips' camera poses)")
            self.origin = fixed_camera_origin(cam2world, "xyz_coding 'log-depth'")
            self.scene = self._median_scene(xyz, cam2world) if cfg.xyz_reference == "scene" else None
            self.motion_scale = moving_scale(self._log_depth_to_reference(xyz[:, 1:], xyz[:, :1]))
        else:
            self.scene = None
            if cfg.xyz_reference == "scene":
                self.scene = self._median_scene(xyz, cam2world)
                self.motion_scale = moving_scale(np.asarray(xyz[:, 1:], np.float32) - self.scene)
            else:
                self.motion_scale = fit_motion_scale(xyz)
        self.background = self.background_origin = None
        if cam2world is not None:
            try:
                self.background_origin = fixed_camera_origin(cam2world).copy()
                self.background = static_background(xyz, self.background_origin)
            except ValueError:
                log("  the demos' camera moves: no static background to snap generated depths onto")
        rgb_u, xyz_u = self._coded(rgb, xyz)
        rgb_u, xyz_u = rgb_u.to(dev), xyz_u.to(dev)
        if cfg.pretrained:
            out["codec_s"], out["codec_loss"] = 0.0, []
            log(f"  codec: the Wan VAE of {cfg.pretrained}, frozen")
        else:
            both = torch.cat([rgb_u, xyz_u])
            s = self.codec.temporal_factor
            starts = range(0, both.shape[2] - 2 * s, s)
            windows = torch.stack([both[:, :, k:k + 1 + 2 * s] for k in starts], 1).flatten(0, 1)
            # Each window's reference is its clip's frame 0 (as coded: absolute, not a change).
            refs = both[:, :, 0].repeat_interleave(len(starts), 0) if cfg.codec_reference else None
            losses = self.codec.fit(windows, steps=cfg.codec_steps, batch=8, seed=seed, references=refs)
            out["codec_s"], out["codec_loss"] = time.perf_counter() - t0, [losses[0], float(np.mean(losses[-10:]))]
            log(f"  codec: {cfg.codec_steps} steps, recon {cfg.codec_loss} {losses[0]:.4f} -> "
                f"{out['codec_loss'][1]:.4f}, {out['codec_s']:.0f} s")
        with torch.no_grad():
            z_rgb, z_xyz = self.codec.encode(rgb_u), self.codec.encode(xyz_u)
        self.stats = latent_statistics(z_rgb, z_xyz, cfg.latent_stats)
        z_rgb = (z_rgb - self._stat("rgb_mean", z_rgb)) / self._stat("rgb_std", z_rgb)
        z_xyz = (z_xyz - self._stat("xyz_mean", z_xyz)) / self._stat("xyz_std", z_xyz)
        text = self.text.encode(list(instructions)).to(dev)
        null = self.text.null(len(instructions)).to(dev)

        def batches():
            while True:
                idx = torch.randint(0, len(z_rgb), (min(cfg.batch, len(z_rgb)),), generator=gen).to(dev)
                drop = (torch.rand(len(idx), generator=gen) < cfg.text_dropout)[:, None, None].to(dev)
                yield idx, torch.where(drop, null[idx], text[idx])

        # Stage 1: RGB only, plain backbone.
        backbone = self.dit.transformer
        low = cfg.dit_train_dtype == "bfloat16"
        t1 = time.perf_counter()
        with bf16_matmuls(backbone, enabled=low):
            losses = _train(backbone.parameters(), cfg.lr, cfg.rgb_steps, batches(), cfg.lr_schedule,
                            lambda idx, txt: rgb_flow_matching_loss(backbone, z_rgb[idx], txt, gen,
                                                                    prediction=cfg.dit_prediction,
                                                                    p_single_history=cfg.single_history))
        out["rgb_s"], out["rgb_loss"] = time.perf_counter() - t1, _ends(losses)
        log(f"  stage 1 (RGB pretrain): {cfg.rgb_steps} steps, loss {_fmt(losses)}, {out['rgb_s']:.0f} s")
        # Stage 2: joint RGB | XYZ with LoRA adapters; the backbone stays frozen.
        trainable = add_lora(self.dit, rank=cfg.lora_rank, alpha=max(1, cfg.lora_rank // 2))
        self.lora = True
        params = [p for n, p in self.dit.named_parameters() if n in set(trainable)]
        t2 = time.perf_counter()
        with bf16_matmuls(self.dit, enabled=low):  # entered after add_lora, so the adapters' layers too
            losses = _train(params, cfg.lr, cfg.joint_steps, batches(), cfg.lr_schedule,
                            lambda idx, txt: flow_matching_loss(self.dit, z_rgb[idx], z_xyz[idx], txt, gen))
        out["joint_s"], out["joint_loss"] = time.perf_counter() - t2, _ends(losses)
        log(f"  stage 2 (joint RGB-XYZ, LoRA rank {cfg.lora_rank}): {cfg.joint_steps} steps, loss "
            f"{_fmt(losses)}, {out['joint_s']:.0f} s")
        self.dit.eval()
        return out

    # -- inference -------------------------------------------------------------------------
    @torch.no_grad()
    def generate(self, rgb0: np.ndarray, xyz0: np.ndarray, instruction: str, frames: int, seed: int,
                 camera=None):
        """First frame (H, W, 3) uint8 + world XYZ -> (frames, H, W, 3) uint8 RGB and world XYZ. `camera`
        (the observation's, fixed): generated points are put onto its pixels' viewing rays."""
        s = self.codec.temporal_factor
        z_rgb, z_xyz = self.encode(rgb0[None, None], xyz0[None, None])
        gen = torch.Generator().manual_seed(seed)
        text = self.text.encode([instruction]).to(self.device)
        lat_rgb, lat_xyz = sample_joint(self.dit, z_rgb, z_xyz, 1 + (frames - 1) // s, text,
                                        self.text.null(1).to(self.device),
                                        steps=self.cfg.sample_steps, cfg_scale=self.cfg.cfg_scale, gen=gen)
        rgb, xyz = self.decode(lat_rgb, lat_xyz, rgb0[None], xyz0[None], camera)
        return rgb[0], xyz[0]

    # -- checkpoints -----------------------------------------------------------------------
    def save(self, directory: Path) -> None:
        directory = Path(directory)
        # From a pretrained folder the codec is its VAE and, unless stage 1 retrained the backbone, the DiT
        # is its transformer plus what trained here: only that is saved (a 14B base is not copied).
        adapters_only = bool(self.cfg.pretrained) and self.cfg.rgb_steps == 0
        if not self.cfg.pretrained:
            self.codec.save(directory)
        if adapters_only:
            from safetensors.torch import save_file as save_tensors

            directory.mkdir(parents=True, exist_ok=True)
            save_tensors({n: p.detach().cpu().contiguous() for n, p in self._adapters().items()},
                         str(directory / "video_model_adapters.safetensors"))
        else:
            save_checkpoint(self.dit, self.cfg.video(), directory, "video_model")
        from safetensors.numpy import save_file

        if self.scene is not None:
            save_file({"xyz": np.ascontiguousarray(self.scene, np.float32)}, str(directory / "scene.safetensors"))
        if self.background is not None:
            # Contiguous copies: safetensors writes an array's buffer as it lies, strides ignored.
            save_file({"depth": np.ascontiguousarray(self.background, np.float32),
                       "origin": np.ascontiguousarray(self.background_origin, np.float64)},
                      str(directory / "background.safetensors"))
        n = self.xyz_norm
        (directory / "world_model.json").write_text(json.dumps({
            "config": asdict(self.cfg), "lora": self.lora, "latent_stats": self.stats,
            "dit_weights": "adapters" if adapters_only else "full",
            "pretrained_fingerprint": pretrained_fingerprint(self.cfg.pretrained) if self.cfg.pretrained else None,
            "motion_scale": self.motion_scale,
            "origin": None if self.origin is None else self.origin.tolist(),
            "xyz_norm": {"low": n.low.tolist(), "high": n.high.tolist(), "centre": n.centre.tolist(),
                         "scale": n.scale}}, indent=2))

    @classmethod
    def load(cls, directory: Path) -> "PointWorldModel":
        directory = Path(directory)
        meta = json.loads((directory / "world_model.json").read_text())
        wm = cls(WorldModelConfig(**meta["config"]))  # from a pretrained folder: its VAE and transformer
        if wm.cfg.pretrained:
            have = pretrained_fingerprint(wm.cfg.pretrained)
            if have != meta.get("pretrained_fingerprint"):
                raise ValueError(f"{directory}: fine-tuned from a pretrained folder whose configs had fingerprint "
                                 f"{meta.get('pretrained_fingerprint')}, but {wm.cfg.pretrained} now has {have}; "
                                 "point `pretrained` at the checkpoint it was trained from")
        else:
            wm.codec = LightCodec.load(directory)
        if meta["lora"]:
            add_lora(wm.dit, rank=wm.cfg.lora_rank, alpha=max(1, wm.cfg.lora_rank // 2))
            wm.lora = True
        if meta.get("dit_weights") == "adapters":
            wm._load_adapters(directory / "video_model_adapters.safetensors")
        else:
            load_weights(wm.dit, directory, "video_model")
        wm.dit.eval()
        n = meta["xyz_norm"]
        wm.xyz_norm = XYZNorm(np.array(n["low"]), np.array(n["high"]), np.array(n["centre"]), float(n["scale"]))
        wm.stats = meta["latent_stats"]
        wm.motion_scale = float(meta["motion_scale"])
        wm.origin = None if meta.get("origin") is None else np.array(meta["origin"], np.float64)
        from safetensors.numpy import load_file

        if (directory / "background.safetensors").exists():
            bg = load_file(str(directory / "background.safetensors"))
            wm.background, wm.background_origin = bg["depth"], bg["origin"]
        if wm.cfg.xyz_reference == "scene":
            wm.scene = load_file(str(directory / "scene.safetensors"))["xyz"]
        return wm


def _train(params, lr: float, steps: int, batches, schedule: str, loss_fn) -> list[float]:
    params = list(params)
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.0, fused=True)  # one kernel for all parameters
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, steps)) if schedule == "cosine" else None
    losses = []
    for _, (idx, txt) in zip(range(steps), batches):
        loss = loss_fn(idx, txt)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        if sched is not None:
            sched.step()
        losses.append(loss.item())
    return losses


def _ends(losses: list[float]) -> list[float]:
    k = max(1, len(losses) // 10)
    return [float(np.mean(losses[:k])), float(np.mean(losses[-k:]))] if losses else [float("nan")] * 2


def _fmt(losses: list[float]) -> str:
    a, b = _ends(losses)
    return f"{a:.3f} -> {b:.3f}"
