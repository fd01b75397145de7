"""Array helpers of the world model: clips as codec videos, first-frame referencing, the XYZ companders
and log depth ratios, a fixed camera's centre and viewing rays, and the snaps of generated points
(background, still colour). Numpy and torch only; no model state."""

from __future__ import annotations

import numpy as np
import torch

from harness.core.geometry import depth_to_xyz


def to_video(x: np.ndarray) -> torch.Tensor:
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


def normalised(xyz: np.ndarray, norm) -> np.ndarray:
    """World XYZ -> the 4DNeX box of `norm` (an XYZNorm); pixels without a depth return (NaN) -> its centre."""
    return np.nan_to_num(norm.apply(xyz), nan=0.0)


def box_centre_filled(xyz0: np.ndarray, norm) -> np.ndarray:
    """A first frame's pixels without a depth return take the 4DNeX box centre of `norm`."""
    return np.where(np.isfinite(xyz0), xyz0, norm.centre).astype(np.float32)


# Resolution (m) of the XYZ change compander near zero: what does not move survives any codec error.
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
    Why: a model unsure whether the arm left a pixel predicts a point in mid-air between the two, which
    Chamfer distance charges the whole way to the nearest surface (docs/pointaction.md §5.7)."""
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
    its XYZ; a moving surface of one colour is the exception it gets wrong (docs/pointaction.md §5.7).
    With `max_log_depth` > 0 (and the camera centre `origin`) a pixel is also left as generated where its
    generated depth is more than that log ratio from the first frame's (a grey arm risen in front of a
    grey floor far behind)."""
    diff = np.abs(rgb[:, 1:].astype(np.int16) - rgb[:, :1].astype(np.int16)).max(-1)
    still = diff < threshold * 255
    if max_log_depth > 0:
        if origin is None:
            raise ValueError("still_colour_snap with max_log_depth needs the camera centre: pass origin=")
        d0 = np.maximum(np.linalg.norm(first - origin, axis=-1), 1e-3)
        d = np.maximum(np.linalg.norm(later - origin, axis=-1), 1e-3)
        still &= np.abs(np.log(d / d0)) < max_log_depth
    return np.where(still[..., None], first, later).astype(np.float32)
