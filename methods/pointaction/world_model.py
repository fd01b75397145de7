"""PointAction's video-to-point model: WorldModelConfig and PointWorldModel (codec, joint RGB-XYZ DiT,
text encoder, latent statistics), its training, sampling and checkpoints.

Training (docs/pointaction.md §3.3) on a task's demo clips (49 frames in the chunk time base, tasks/chunks.py):
  1. the latent codec learns RGB and XYZ clips as the XYZ coding codes them (xyz_codings.py);
  2. stage 1: the plain Wan backbone is pretrained on RGB latents alone (standing in for LVP's
     large-scale video pretraining, which cannot be had here);
  3. stage 2: the backbone is wrapped as the joint RGB | XYZ model and fine-tuned with LoRA (peft).
Latents are normalised by statistics of the training set, stored with the checkpoint together with the
4DNeX box. Text is dropped for 10 % of training clips, so classifier-free guidance on the instruction has
an unconditional branch. XYZ stays in the world frame (the simulator cameras are static).
Array helpers: world_geometry.py; pretrained Wan folders: pretrained.py.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from harness.core.geometry import XYZNorm, fit_4dnex
from harness.core.identity import OMIT_AT_DEFAULT
from harness.core.progress import Meter
from methods.common.checkpoint import load_weights, save_checkpoint
from methods.common.codec import CODEC_LOSSES, LightCodec, LightCodecConfig, WanVAECodec
from methods.common.low_precision import bf16_matmuls
from methods.pointaction.pretrained import check_pretrained_config, pretrained_fingerprint, pretrained_video_config
from methods.pointaction.text_encoder import make_text_encoder
from methods.common.video_model import PREDICTIONS
from methods.common.video_model import PRESETS as DIT_PRESETS
from methods.common.video_model import (ChannelJointDiT, JointVideoDiT, VideoModelConfig, add_lora, flow_matching_loss,
                                             make_backbone, rgb_flow_matching_loss, sample_joint)
from methods.pointaction.world_geometry import (box_centre_filled, camera_rays, fixed_camera_origin, normalised,
                                                onto_rays, rgb_to_unit, snap_to_background, static_background,
                                                still_colour_snap, to_video)
from methods.pointaction.xyz_codings import XYZ_CODINGS, XYZ_REFERENCES, make_coding

# How the DiT's latents are normalised by the training set's statistics: per "channel", or each channel's
# mean per latent frame and place (docs/pointaction.md §5.4).
LATENT_STATS = ("channel", "position")
LR_SCHEDULES = ("constant", "cosine")
FIRST_XYZ = ("given", "generated")
LAYOUTS = ("width", "channels")


def latent_statistics(z_rgb: torch.Tensor, z_xyz: torch.Tensor, kind: str) -> dict:
    """Training latents (N, C, F, h, w) -> the stats dict stored with the checkpoint (LATENT_STATS)."""
    dims = (0, 2, 3, 4)
    out = {}
    for name, z in (("rgb", z_rgb), ("xyz", z_xyz)):
        mean = z.mean(0) if kind == "position" else z.mean(dims)[:, None, None, None]
        out[f"{name}_mean"] = (mean if kind == "position" else mean.flatten()).tolist()
        out[f"{name}_std"] = (z - mean).std(dims).clamp_min(1e-3).tolist()
    return out


@dataclass(frozen=True)
class WorldModelConfig:
    model: str = "tiny"
    codec_channels: int = 16
    latent_channels: int = 8
    spatial_factor: int = 4  # 64 x 64 frames -> 16 x 16 latents
    codec_reference: bool = False  # the light codec decodes with the clip's first frame beside the latents (§5.1)
    codec_loss: str = "mse"  # the light codec's reconstruction loss: "mse" | "l1" (LightCodecConfig.loss; §5.1)
    codec_train_dtype: str = "float32"  # its convolutions' precision in training (LightCodecConfig.train_dtype; §6)
    # The DiT stages' linear and convolution layers multiply in bfloat16 while training: "float32" |
    # "bfloat16" (methods/common/low_precision.bf16_matmuls; docs/pointaction.md §6).
    dit_train_dtype: str = "float32"
    xyz_coding: str = "change"  # how later XYZ frames are coded (XYZ_CODINGS; docs/pointaction.md §5.2)
    xyz_reference: str = "first"  # what "change" / "log-depth" measure from (XYZ_REFERENCES; §5.3)
    # Generated depths in the gap between a pixel's first-frame surface and its static background are
    # put on one of the two (snap_to_background); 0: off (docs/pointaction.md §5.7).
    background_snap: float = 0.0
    # Later frames' points are frame 0's where the generated RGB stayed within this fraction of full
    # scale of frame 0's (still_colour_snap); 0: off (§5.7).
    colour_snap: float = 0.0
    # ... and only where the generated depth is within this log ratio of frame 0's; 0: no such condition (§5.7).
    colour_snap_depth: float = 0.0
    dit: str = ""  # the DiT's size preset where it differs from `model`'s ("": the same; §4.4)
    dit_prediction: str = "velocity"  # the DiT's output: "velocity" | "sample" (VideoModelConfig.prediction; §5.5)
    latent_stats: str = "channel"  # latents centred per "channel" | per "position" (LATENT_STATS; §5.4)
    codec_steps: int = 150
    rgb_steps: int = 120
    joint_steps: int = 120
    lora_rank: int = 8
    sample_steps: int = 8
    batch: int = 4
    lr: float = 1e-3
    # The DiT stages' learning rate over their steps: "constant" | "cosine" (annealed to 0 by the last
    # step); single_history: VideoModelConfig.p_single_history, for both stages (§5.5).
    lr_schedule: str = "constant"
    single_history: float = 0.0
    cfg_scale: float = 2.5
    text_dropout: float = 0.1
    text_encoder: str = "hashed"  # "umt5" with text_encoder_path: Wan's real text encoder
    text_encoder_path: str = ""
    # A diffusers-format Wan 2.1 / LVP folder: the DiT starts from its transformer (its sizes, not `model`'s),
    # the codec is its VAE, frozen; stage 1 runs only if rgb_steps > 0. "": all trained here (§8).
    pretrained: str = ""
    # What a rollout is generated from: "given" (the first RGB frame and its true XYZ) or "generated" (the
    # first RGB frame alone, as in the paper: the first XYZ frame is generated with the rest). Left out of
    # part keys and budget fingerprints at "given", which stay what they were (FIRST_XYZ).
    first_xyz: str = field(default="given", metadata={OMIT_AT_DEFAULT: True})
    # How RGB and XYZ latents are joined: "width" (PointAction's: side by side, a modality embedding each,
    # shared RoPE; RGB-pretrained first, LoRA after) or "channels" (one token holds both: the RGB-D
    # models' layout, TesserAct's role in the gen4d suite; all of it trained at once). LAYOUTS.
    layout: str = field(default="width", metadata={OMIT_AT_DEFAULT: True})

    def __post_init__(self) -> None:
        if self.xyz_coding not in XYZ_CODINGS:
            raise ValueError(f"world model xyz_coding {self.xyz_coding!r}: choose one of {list(XYZ_CODINGS)}")
        if self.xyz_reference not in XYZ_REFERENCES:
            raise ValueError(f"world model xyz_reference {self.xyz_reference!r}: choose one of {list(XYZ_REFERENCES)}")
        if self.xyz_reference == "scene" and self.xyz_coding in ("ray-depth", "absolute"):
            raise ValueError(f"world model xyz_reference 'scene' needs xyz_coding 'change' or 'log-depth', "
                             f"not {self.xyz_coding!r}")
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
        if self.first_xyz not in FIRST_XYZ:
            raise ValueError(f"world model first_xyz {self.first_xyz!r}: choose one of {list(FIRST_XYZ)}")
        if self.first_xyz == "generated" and self.codec_reference:
            raise ValueError("world model first_xyz 'generated' has no true first frame for the codec to decode "
                             "beside the latents: set codec_reference false")
        if self.layout not in LAYOUTS:
            raise ValueError(f"world model layout {self.layout!r}: choose one of {list(LAYOUTS)}")
        if self.layout == "channels" and (self.first_xyz == "generated" or self.pretrained):
            raise ValueError("world model layout 'channels' shares one noise level per token and trains from "
                             "scratch: it needs first_xyz 'given' and no pretrained folder")
        if self.pretrained:
            check_pretrained_config(self)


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
            self.dit = ChannelJointDiT(vcfg) if cfg.layout == "channels" else JointVideoDiT(vcfg, make_backbone(vcfg))
        text_path = cfg.text_encoder_path or (cfg.pretrained if cfg.text_encoder == "umt5" else "")
        self.text = make_text_encoder(cfg.text_encoder, vcfg.text_dim, text_path or None)
        self.xyz_norm: XYZNorm | None = None
        c = self.codec.latent_channels
        self.stats = {"rgb_mean": [0.0] * c, "rgb_std": [1.0] * c, "xyz_mean": [0.0] * c, "xyz_std": [1.0] * c}
        self.lora = False
        self.coding = make_coding(cfg.xyz_coding, cfg.xyz_reference)  # how the codec sees clips (xyz_codings.py)
        # The demos' static background depth (H, W) and the fixed camera centre it was seen from; None
        # where the demos' camera moved (or fit had no camera poses): then nothing is snapped.
        self.background: np.ndarray | None = None
        self.background_origin: np.ndarray | None = None

    @property
    def generates_first_xyz(self) -> bool:
        return self.cfg.first_xyz == "generated"

    # What the coding fitted, read through the model.
    motion_scale = property(lambda self: self.coding.motion_scale)
    origin = property(lambda self: self.coding.origin)
    scene = property(lambda self: self.coding.scene)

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

    def _coded(self, rgb: np.ndarray, xyz: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, T, H, W, 3) uint8 RGB and world XYZ -> (N, 3, T, H, W) each as the codec sees them."""
        xyz = np.asarray(xyz, np.float32)
        return self.coding.code_rgb(to_video(rgb_to_unit(rgb))), self.coding.code_xyz(xyz, self.xyz_norm)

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
        With the (fixed) `camera`, later frames' points are put onto their pixels' viewing rays. xyz0 None:
        the first XYZ frame is the generated one (first_xyz "generated")."""
        first_rgb = to_video(rgb_to_unit(rgb0[:, None]))
        first = None if xyz0 is None else box_centre_filled(np.asarray(xyz0, np.float32), self.xyz_norm)[:, None]
        dev = self.device
        ref_rgb, ref_xyz = ((first_rgb[:, :, 0].to(dev), to_video(normalised(first, self.xyz_norm))[:, :, 0].to(dev))
                            if self.cfg.codec_reference else (None, None))
        z_rgb, z_xyz = z_rgb.to(dev), z_xyz.to(dev)
        rgb = self.codec.decode(z_rgb * self._stat("rgb_std", z_rgb) + self._stat("rgb_mean", z_rgb), ref_rgb).cpu()
        rgb = self.coding.decode_rgb(rgb, first_rgb)  # frame 0 is the given one exactly, however coded
        rgb = ((rgb.permute(0, 2, 3, 4, 1).numpy() + 1) * 127.5).clip(0, 255).round().astype(np.uint8)
        z_xyz = z_xyz * self._stat("xyz_std", z_xyz) + self._stat("xyz_mean", z_xyz)
        code = self.codec.decode(z_xyz, ref_xyz).cpu().permute(0, 2, 3, 4, 1).numpy()
        shape = code.shape[2:4]
        origin, rays = camera_rays(camera, shape) if camera is not None else (None, None)
        if first is None:  # frame 0 is coded as it is, in the 4DNeX box
            first = self.xyz_norm.invert(code[:, :1]).astype(np.float32)
            first = first if origin is None else onto_rays(first, origin, rays)
        code = code[:, 1:]
        later = self.coding.decode_later(code, first, origin, rays, self.xyz_norm)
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

    # -- training --------------------------------------------------------------------------
    def _measure_background(self, xyz: np.ndarray, cam2world: np.ndarray | None) -> bool:
        """The clips' static background from their one fixed camera (None without camera poses); False
        where the clips come from more than one camera (then there is none)."""
        self.background = self.background_origin = None
        if cam2world is None:
            return True
        try:
            self.background_origin = fixed_camera_origin(cam2world).copy()
        except ValueError:
            return False
        self.background = static_background(xyz, self.background_origin)
        return True

    def fit(self, rgb: np.ndarray, xyz: np.ndarray, instructions: list[str], seed: int = 0, log=print,
            cam2world: np.ndarray | None = None) -> dict:
        """rgb, xyz: (N, T, H, W, 3) demo clips; instructions: one per clip; cam2world (N, 4, 4): each clip's
        camera pose (the ray-depth and log-depth codings and the "scene" reference need it; a fixed one
        gives the static background). Trains on the
        model's device (`to`). Returns timings (s) and losses."""
        cfg, out, dev = self.cfg, {}, self.device
        gen = torch.Generator().manual_seed(seed)
        torch.manual_seed(seed)
        self.xyz_norm = fit_4dnex(xyz)
        t0 = time.perf_counter()
        self.coding.fit(xyz, cam2world, self.xyz_norm)  # what the coding measures against (xyz_codings.py)
        if not self._measure_background(xyz, cam2world):
            log("  the clips come from more than one camera: no static background to snap generated depths onto")
        rgb_u, xyz_u = self._coded(rgb, xyz)
        rgb_u, xyz_u = rgb_u.to(dev), xyz_u.to(dev)
        if cfg.pretrained:
            out["codec_s"], out["codec_loss"] = 0.0, []
            log(f"  codec: the Wan VAE of {cfg.pretrained}, frozen")
        else:  # the codec on 9-frame windows (its receptive field is one latent frame, so windows suffice)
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
            return _batches(len(z_rgb), text, null, cfg, gen, dev)

        low = cfg.dit_train_dtype == "bfloat16"
        if cfg.layout == "channels":
            return self._fit_channels(z_rgb, z_xyz, batches, gen, low, out, log)
        # Stage 1: RGB only, plain backbone.
        backbone = self.dit.transformer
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
                            lambda idx, txt: flow_matching_loss(self.dit, z_rgb[idx], z_xyz[idx], txt, gen,
                                                                self.generates_first_xyz))
        out["joint_s"], out["joint_loss"] = time.perf_counter() - t2, _ends(losses)
        log(f"  stage 2 (joint RGB-XYZ, LoRA rank {cfg.lora_rank}): {cfg.joint_steps} steps, loss "
            f"{_fmt(losses)}, {out['joint_s']:.0f} s")
        self.dit.eval()
        return out

    def _fit_channels(self, z_rgb, z_xyz, batches, gen, low: bool, out: dict, log) -> dict:
        """The channel layout: the joint objective on every weight for both stages' steps (its input and
        output layers are new, so there is no RGB-only stage to start from)."""
        cfg = self.cfg
        steps = cfg.rgb_steps + cfg.joint_steps
        t = time.perf_counter()
        with bf16_matmuls(self.dit, enabled=low):
            losses = _train(self.dit.parameters(), cfg.lr, steps, batches(), cfg.lr_schedule,
                            lambda idx, txt: flow_matching_loss(self.dit, z_rgb[idx], z_xyz[idx], txt, gen))
        out["joint_s"], out["joint_loss"] = time.perf_counter() - t, _ends(losses)
        log(f"  joint RGB + XYZ channels, every weight: {steps} steps, loss {_fmt(losses)}, {out['joint_s']:.0f} s")
        self.dit.eval()
        return out

    def post_train(self, rgb: np.ndarray, xyz: np.ndarray, instructions: list[str], steps: int, seed: int = 0,
                   log=print, cam2world: np.ndarray | None = None) -> dict:
        """Post-training (the paper's 1,000 iterations on the benchmark's seen split): stage 2's objective,
        from this pretrained model, on another training set for `steps`. What pretraining fitted stays (the
        codec, the 4DNeX box, the latent statistics, the coding's scale), so the backbone sees latents as it
        learned them; the static background, a property of the evaluated scenes' camera, is measured again."""
        cfg, dev = self.cfg, self.device
        if not self.lora and cfg.layout != "channels":
            raise ValueError("post_train continues stage 2's adapters: give it a model that `fit` trained")
        gen = torch.Generator().manual_seed(seed + 1)  # draws apart from pretraining's (same first seed)
        torch.manual_seed(seed + 1)
        self._measure_background(xyz, cam2world)  # several cameras: nothing to snap onto
        z_rgb, z_xyz = self.encode(rgb, xyz)  # normalised as in pretraining
        text = self.text.encode(list(instructions)).to(dev)
        null = self.text.null(len(instructions)).to(dev)
        # The channel layout has no adapters: every weight goes on training.
        params = list(self.dit.parameters()) if cfg.layout == "channels" else list(self._adapters().values())
        self.dit.train()
        t0 = time.perf_counter()
        with bf16_matmuls(self.dit, enabled=cfg.dit_train_dtype == "bfloat16"):
            losses = _train(params, cfg.lr, steps, _batches(len(z_rgb), text, null, cfg, gen, dev), cfg.lr_schedule,
                            lambda idx, txt: flow_matching_loss(self.dit, z_rgb[idx], z_xyz[idx], txt, gen,
                                                                self.generates_first_xyz))
        self.dit.eval()
        out = {"post_s": time.perf_counter() - t0, "post_loss": _ends(losses)}
        log(f"  post-training (joint RGB-XYZ adapters) on {len(z_rgb)} clips: {steps} steps, loss {_fmt(losses)}, "
            f"{out['post_s']:.0f} s")
        return out

    # -- inference -------------------------------------------------------------------------
    @torch.no_grad()
    def generate(self, rgb0: np.ndarray, xyz0: np.ndarray, instruction: str, frames: int, seed: int,
                 camera=None):
        """First frame (H, W, 3) uint8 + world XYZ -> (frames, H, W, 3) uint8 RGB and world XYZ. `camera`
        (the observation's, fixed): generated points are put onto its pixels' viewing rays."""
        s = self.codec.temporal_factor
        if self.generates_first_xyz:  # the paper's input: the image alone; xyz0 is not read
            xyz0 = np.broadcast_to(np.asarray(self.xyz_norm.centre, np.float32), rgb0.shape)
        z_rgb, z_xyz = self.encode(rgb0[None, None], xyz0[None, None])
        gen = torch.Generator().manual_seed(seed)
        text = self.text.encode([instruction]).to(self.device)
        lat_rgb, lat_xyz = sample_joint(self.dit, z_rgb, None if self.generates_first_xyz else z_xyz,
                                        1 + (frames - 1) // s, text, self.text.null(1).to(self.device),
                                        steps=self.cfg.sample_steps, cfg_scale=self.cfg.cfg_scale, gen=gen)
        rgb, xyz = self.decode(lat_rgb, lat_xyz, rgb0[None], None if self.generates_first_xyz else xyz0[None],
                               camera)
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

        self.coding.save(directory)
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
            **self.coding.meta(),  # motion_scale, origin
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
        wm.coding.load(meta, directory)
        from safetensors.numpy import load_file

        if (directory / "background.safetensors").exists():
            bg = load_file(str(directory / "background.safetensors"))
            wm.background, wm.background_origin = bg["depth"], bg["origin"]
        return wm


def _batches(n: int, text: torch.Tensor, null: torch.Tensor, cfg: WorldModelConfig, gen: torch.Generator,
             dev: torch.device):
    """Endless (clip indices, text tokens) batches; a clip's text is dropped (null) at cfg.text_dropout."""
    while True:
        idx = torch.randint(0, n, (min(cfg.batch, n),), generator=gen).to(dev)
        drop = (torch.rand(len(idx), generator=gen) < cfg.text_dropout)[:, None, None].to(dev)
        yield idx, torch.where(drop, null[idx], text[idx])


def _train(params, lr: float, steps: int, batches, schedule: str, loss_fn) -> list[float]:
    params = list(params)
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.0, fused=True)  # one kernel for all parameters
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, steps)) if schedule == "cosine" else None
    losses = []
    meter = Meter(steps, "train world model", unit="steps")
    for _, (idx, txt) in zip(range(steps), batches):
        loss = loss_fn(idx, txt)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        if sched is not None:
            sched.step()
        losses.append(loss.item())
        meter.advance(note=f"loss {losses[-1]:.3f}")
    meter.close()
    return losses


def _ends(losses: list[float]) -> list[float]:
    k = max(1, len(losses) // 10)
    return [float(np.mean(losses[:k])), float(np.mean(losses[-k:]))] if losses else [float("nan")] * 2


def _fmt(losses: list[float]) -> str:
    a, b = _ends(losses)
    return f"{a:.3f} -> {b:.3f}"
