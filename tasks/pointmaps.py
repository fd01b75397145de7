"""Depth + camera -> world-frame XYZ pointmaps, and projection of world points into the image."""

from __future__ import annotations

import numpy as np

from harness.api import CameraSpec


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
