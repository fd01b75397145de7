"""How the world model's codec sees a clip (WorldModelConfig.xyz_coding), one class per coding: what it
fits on the demo clips, how it codes a clip's RGB and XYZ for the codec, how it decodes generated frames
back to world XYZ, and what of it the checkpoint keeps.

The referenced codings code a clip against its first frame, which a rollout is always given exactly
(docs/pointaction.md §5.1): RGB frame 0 as it is and later frames as half their change; XYZ frame 0
normalised into the 4DNeX box and later frames relative to a reference (§5.2, §5.3). "absolute" codes
every frame as it is, as a pretrained Wan VAE expects (§8).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from methods.pointaction.world_geometry import (box_centre_filled, compand, expand, fit_motion_scale,
                                                fixed_camera_origin, log_depth_ratio, moving_scale, normalised,
                                                onto_rays, referenced, safe_log_ratio, to_video, unreferenced)

# What "change" and "log-depth" measure later frames from: the clip's frame 0, or the demos' median
# first frame (docs/pointaction.md §5.3).
XYZ_REFERENCES = ("first", "scene")


class XYZCoding:
    """A referenced coding; subclasses say how later XYZ frames are coded (`code_later`, `decode_later`)
    and what they fit (`fit`). State: `motion_scale` (what codes as 1), `origin` (the fixed camera's centre,
    where the coding uses it), `scene` (xyz_reference "scene": the demos' median first frame (H, W, 3))."""

    name = ""

    def __init__(self, reference: str = "first") -> None:
        self.reference = reference
        self.motion_scale = 0.01  # the largest coded XYZ change: metres, or log depth ratio
        self.origin: np.ndarray | None = None
        self.scene: np.ndarray | None = None

    # -- fitting ---------------------------------------------------------------------------
    def fit(self, xyz: np.ndarray, cam2world: np.ndarray | None, norm) -> None:
        """Demo clips (N, T, H, W, 3) world XYZ, their camera poses (N, 4, 4) or None, the fitted 4DNeX box."""
        raise NotImplementedError

    def _fixed_origin(self, cam2world: np.ndarray | None) -> np.ndarray:
        if cam2world is None:
            raise ValueError(f"world model xyz_coding '{self.name}': fit needs cam2world= (the clips' camera poses)")
        return fixed_camera_origin(cam2world, f"xyz_coding '{self.name}'")

    def _median_scene(self, xyz: np.ndarray, cam2world: np.ndarray | None, norm) -> np.ndarray:
        """xyz_reference 'scene': the clips' per-pixel median first frame (H, W, 3), from one fixed camera."""
        if cam2world is None:
            raise ValueError("world model xyz_reference 'scene' needs the clips' camera poses: fit(..., cam2world=)")
        fixed_camera_origin(cam2world, "xyz_reference 'scene'", "xyz_reference 'first'")
        with np.errstate(all="ignore"):  # a pixel without a depth return in every demo: the box centre
            return box_centre_filled(np.nanmedian(np.asarray(xyz[:, 0], np.float32), axis=0), norm)

    def _reference(self, first: np.ndarray) -> np.ndarray:
        """What later frames are measured from, (N, 1, H, W, 3), given the clips' first frames."""
        if self.reference == "first":
            return first
        if self.scene is None or self.scene.shape != first.shape[2:]:
            have = None if self.scene is None else self.scene.shape
            raise ValueError(f"world model xyz_reference 'scene': its scene is {have}, the frames are "
                             f"{first.shape[2:]}; generate at the demos' image size")
        return np.broadcast_to(self.scene, first.shape)

    # -- coding ----------------------------------------------------------------------------
    def code_rgb(self, unit: torch.Tensor) -> torch.Tensor:
        """(N, 3, T, H, W) RGB in [-1, 1] -> as the codec sees it."""
        return referenced(unit)

    def decode_rgb(self, decoded: torch.Tensor, first: torch.Tensor) -> torch.Tensor:
        """The codec's RGB output + the true first frame (N, 3, 1, H, W) -> the clip in [-1, 1], frame 0 exact."""
        return unreferenced(decoded, first)

    def code_xyz(self, xyz: np.ndarray, norm) -> torch.Tensor:
        """(N, T, H, W, 3) float32 world XYZ -> (N, 3, T, H, W) as the codec sees it: frame 0 in the 4DNeX box."""
        return torch.cat([to_video(normalised(xyz[:, :1], norm)), to_video(self.code_later(xyz))], dim=2)

    def code_later(self, xyz: np.ndarray) -> np.ndarray:
        """(N, T, H, W, 3) world XYZ -> (N, T-1, H, W, 3) the later frames' code."""
        raise NotImplementedError

    def decode_later(self, code: np.ndarray, first: np.ndarray, origin: np.ndarray | None,
                     rays: np.ndarray | None, norm) -> np.ndarray:
        """Decoded later frames' code (N, T-1, H, W, 3) + the true first frame (N, 1, H, W, 3) -> world XYZ;
        `origin`, `rays`: the fixed camera's centre and viewing rays (camera_rays), or None without one."""
        raise NotImplementedError

    def _need_rays(self, origin: np.ndarray | None) -> None:
        if origin is None:
            raise ValueError(f"world model with xyz_coding '{self.name}' decodes along the camera's rays: "
                             "pass camera= (the observation's CameraSpec)")

    # -- checkpoint ------------------------------------------------------------------------
    def meta(self) -> dict:
        """What world_model.json keeps of the coding."""
        return {"motion_scale": self.motion_scale, "origin": None if self.origin is None else self.origin.tolist()}

    def save(self, directory: Path) -> None:
        from safetensors.numpy import save_file

        if self.scene is not None:
            save_file({"xyz": np.ascontiguousarray(self.scene, np.float32)}, str(Path(directory) / "scene.safetensors"))

    def load(self, meta: dict, directory: Path) -> None:
        """From world_model.json's `meta` and the checkpoint folder."""
        from safetensors.numpy import load_file

        self.motion_scale = float(meta["motion_scale"])
        self.origin = None if meta.get("origin") is None else np.array(meta["origin"], np.float64)
        if self.reference == "scene":
            self.scene = load_file(str(Path(directory) / "scene.safetensors"))["xyz"]


class ChangeCoding(XYZCoding):
    """Each axis' metric change from the reference, mu-law companded (compand)."""

    name = "change"

    def fit(self, xyz, cam2world, norm) -> None:
        if self.reference == "scene":
            self.scene = self._median_scene(xyz, cam2world, norm)
            self.motion_scale = moving_scale(np.asarray(xyz[:, 1:], np.float32) - self.scene)
        else:
            self.scene = None
            self.motion_scale = fit_motion_scale(xyz)

    def code_later(self, xyz):
        return compand(np.nan_to_num(xyz[:, 1:] - self._reference(xyz[:, :1]), nan=0.0), self.motion_scale)

    def decode_later(self, code, first, origin, rays, norm):
        later = self._reference(first) + expand(code, self.motion_scale)
        return later if origin is None else onto_rays(later, origin, rays)


class RayDepthCoding(XYZCoding):
    """The companded log ratio of each pixel's depth along its fixed camera ray to frame 0's, so decoded
    points are on their rays by construction."""

    name = "ray-depth"

    def fit(self, xyz, cam2world, norm) -> None:
        self.origin = self._fixed_origin(cam2world)
        self.motion_scale = moving_scale(log_depth_ratio(xyz, self.origin))

    def code_later(self, xyz):
        # One channel of information, repeated on the codec's three; decoding averages the three copies.
        return np.repeat(compand(log_depth_ratio(xyz, self.origin), self.motion_scale)[..., None], 3, -1)

    def decode_later(self, code, first, origin, rays, norm):
        self._need_rays(origin)
        depth0 = np.linalg.norm(first - origin, axis=-1, keepdims=True)
        depth = depth0 * np.exp(expand(code.mean(-1, keepdims=True), self.motion_scale))
        return (origin + depth * rays).astype(np.float32)


class LogDepthCoding(XYZCoding):
    """The log ratio of each pixel's depth to its reference's, linear in [-1, 1] (not companded): the same
    code error is the same fraction of every depth."""

    name = "log-depth"

    def fit(self, xyz, cam2world, norm) -> None:
        self.origin = self._fixed_origin(cam2world)
        self.scene = self._median_scene(xyz, cam2world, norm) if self.reference == "scene" else None
        self.motion_scale = moving_scale(self._log_depth_to_reference(xyz[:, 1:], xyz[:, :1]))

    def _log_depth_to_reference(self, later: np.ndarray, first: np.ndarray) -> np.ndarray:
        """log(depth / reference depth) along each pixel's ray from the fixed camera centre, (N, T, H, W);
        0 where either has no depth return."""
        ref = np.linalg.norm(np.asarray(self._reference(first), np.float64) - self.origin, axis=-1)
        return safe_log_ratio(np.linalg.norm(np.asarray(later, np.float64) - self.origin, axis=-1), ref)

    def code_later(self, xyz):
        ratio = self._log_depth_to_reference(xyz[:, 1:], xyz[:, :1])
        return np.repeat(np.clip(ratio / self.motion_scale, -1.0, 1.0)[..., None], 3, -1).astype(np.float32)

    def decode_later(self, code, first, origin, rays, norm):
        self._need_rays(origin)
        ref = np.linalg.norm(self._reference(first) - origin, axis=-1, keepdims=True)
        depth = ref * np.exp(self.motion_scale * code.mean(-1, keepdims=True))
        return (origin + depth * rays).astype(np.float32)


class AbsoluteCoding(XYZCoding):
    """Every frame as it is: RGB in [-1, 1], XYZ in the 4DNeX box, as 4DNeX feeds the Wan VAE."""

    name = "absolute"

    def fit(self, xyz, cam2world, norm) -> None:
        self.scene, self.motion_scale = None, 1.0  # nothing is coded relative to anything

    def code_rgb(self, unit):
        return unit

    def decode_rgb(self, decoded, first):
        return torch.cat([first, decoded[:, :, 1:]], dim=2)  # frame 0 is the given one exactly

    def code_xyz(self, xyz, norm):
        return to_video(normalised(xyz, norm))

    def decode_later(self, code, first, origin, rays, norm):
        later = norm.invert(code)  # the later frames themselves, 4DNeX-normalised
        return later if origin is None else onto_rays(later, origin, rays)


CODINGS: dict[str, type[XYZCoding]] = {c.name: c for c in (ChangeCoding, RayDepthCoding, LogDepthCoding,
                                                            AbsoluteCoding)}
# How the codec sees XYZ frames after the first (docs/pointaction.md §5.2).
XYZ_CODINGS = tuple(CODINGS)


def make_coding(coding: str, reference: str = "first") -> XYZCoding:
    """The coding named in the config (XYZ_CODINGS), measuring from `reference` (XYZ_REFERENCES)."""
    return CODINGS[coding](reference)
