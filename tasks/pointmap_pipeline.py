"""From depth and cameras to the pointmaps the 4D model learns: XYZ in the first camera's frame (the
4DNeX normalisation itself is harness.core.geometry.fit_4dnex), and a filter that rejects clips whose
camera parameters are corrupt."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from harness.core.geometry import CameraSpec, depth_to_xyz


def camera_problems(camera: CameraSpec, tol: float = 1e-3) -> list[str]:
    """Why a camera's parameters are corrupt (empty when they are fine)."""
    k, m = np.asarray(camera.intrinsics, float), np.asarray(camera.cam2world, float)
    out = []
    if k.shape != (3, 3) or m.shape != (4, 4):
        return [f"bad shapes: intrinsics {k.shape}, cam2world {m.shape}"]
    if not (np.isfinite(k).all() and np.isfinite(m).all()):
        return ["non-finite camera parameters"]
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        out.append("non-positive focal length")
    r = m[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > tol or abs(np.linalg.det(r) - 1) > tol:
        out.append("rotation is not orthonormal")
    return out


def to_first_camera(depth: np.ndarray, cameras: list[CameraSpec]) -> np.ndarray:
    """(T, H, W) depth + per-frame cameras -> (T, H, W, 3) XYZ in frame 0's camera coordinates."""
    world2cam0 = cameras[0].world2cam
    out = []
    for d, cam in zip(depth, cameras):
        w = depth_to_xyz(d, cam)
        out.append(w @ world2cam0[:3, :3].T + world2cam0[:3, 3])
    return np.stack(out).astype(np.float32)


@dataclass
class FilterReport:
    kept: int = 0
    rejected: Counter = None

    def __post_init__(self):
        self.rejected = self.rejected or Counter()

    def __str__(self) -> str:
        why = ", ".join(f"{n} {r}" for r, n in self.rejected.most_common()) or "none"
        return f"kept {self.kept} clips, rejected {sum(self.rejected.values())} ({why})"


def filter_clips(clips: list[list[CameraSpec]]) -> tuple[list[int], FilterReport]:
    """Indices of the clips whose every camera is sound, and a count of what was rejected and why."""
    report, keep = FilterReport(), []
    for i, cams in enumerate(clips):
        problems = sorted({p for c in cams for p in camera_problems(c)})
        if problems:
            report.rejected.update(problems[:1])  # one reason per clip: the counts add up to the clips
        else:
            keep.append(i)
            report.kept += 1
    return keep, report
