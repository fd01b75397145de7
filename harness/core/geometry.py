"""Cameras and pointmaps: depth + camera -> world-frame XYZ, projection of world points into the image,
and the 4DNeX normalisation of a clip's XYZ. `Observation.xyz` is `depth_to_xyz(depth, camera)`:
tasks make it, methods rely on it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraSpec:
    """Pinhole camera: OpenCV intrinsics and the camera-to-world pose (OpenCV axes: x right, y down, z forward)."""

    intrinsics: np.ndarray  # (3, 3) float64
    cam2world: np.ndarray  # (4, 4) float64

    @property
    def world2cam(self) -> np.ndarray:
        return np.linalg.inv(self.cam2world)


def depth_to_xyz(depth: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """Back-project a metric depth map (H, W; distance along the optical axis) to world XYZ (H, W, 3).

    Pixels with no depth (0 or non-finite) get NaN, so they are never mistaken for a real point.
    Pixel (u, v) is taken at its centre (u + 0.5, v + 0.5), the OpenCV convention.
    """
    h, w = depth.shape
    k = camera.intrinsics
    u, v = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
    z = depth.astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    z = np.where(valid, z, np.nan)  # inf * 0 in the matmul would warn; NaN just propagates
    x = (u - k[0, 2]) * z / k[0, 0]
    y = (v - k[1, 2]) * z / k[1, 1]
    cam = np.stack([x, y, z], axis=-1)
    world = cam @ camera.cam2world[:3, :3].T + camera.cam2world[:3, 3]
    world[~valid] = np.nan
    return world.astype(np.float32)


def project(points: np.ndarray, camera: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) -> pixel coordinates (N, 2) as (u, v) floats, and their depth (N,)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cam = (p - camera.cam2world[:3, 3]) @ camera.cam2world[:3, :3]
    z = cam[:, 2]
    uv = np.stack([cam[:, 0] / z * camera.intrinsics[0, 0] + camera.intrinsics[0, 2],
                   cam[:, 1] / z * camera.intrinsics[1, 1] + camera.intrinsics[1, 2]], axis=-1)
    return uv, z


def gl_to_cv(cam2world_gl: np.ndarray) -> np.ndarray:
    """OpenGL camera axes (x right, y up, looking down -z) -> OpenCV axes (x right, y down, +z)."""
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    return np.asarray(cam2world_gl, dtype=np.float64) @ flip


@dataclass(frozen=True)
class XYZNorm:
    """The 4DNeX normalisation of one clip: x_norm = (x - centre) / scale, each axis clipped first."""

    low: np.ndarray  # (3,) per-axis 2nd percentile
    high: np.ndarray  # (3,) per-axis 98th percentile
    centre: np.ndarray  # (3,)
    scale: float  # the largest half-range: one isotropic scale, so shapes are not distorted

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        return ((np.clip(xyz, self.low, self.high) - self.centre) / self.scale).astype(np.float32)

    def invert(self, xyz_norm: np.ndarray) -> np.ndarray:
        return (xyz_norm * self.scale + self.centre).astype(np.float32)


def fit_4dnex(xyz: np.ndarray, lo_pct: float = 2.0, hi_pct: float = 98.0) -> XYZNorm:
    """Per-axis percentile clip, centre = (min + max) / 2, scale = the largest half-range -> [-1, 1]."""
    pts = xyz.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(1)]
    if not len(pts):
        raise ValueError("no finite points to normalise")
    low, high = np.percentile(pts, lo_pct, axis=0), np.percentile(pts, hi_pct, axis=0)
    centre = (low + high) / 2
    scale = float(max((high - low).max() / 2, 1e-6))
    return XYZNorm(low, high, centre, scale)
