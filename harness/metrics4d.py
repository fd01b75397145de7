"""Metrics that compare a predicted 4D rollout with ground truth (4DNeX-style).

A rollout is a sequence of per-frame pointmaps, ``(T, H, W, 3)`` in the world
frame, seen by one fixed camera ``world2cam``. Geometry is scored with the
symmetric Chamfer-L1 distance between per-frame point sets, and depth with
AbsRel of the camera-frame z. Frame 0 is the conditioning frame a model is
given, so by default it is not scored. ``persistence_baseline`` (repeat frame 0)
is the floor a 4D model has to beat: a static scene already scores perfectly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "FrameMetrics",
    "abs_rel",
    "chamfer_l1",
    "depth_from_xyz",
    "frame_metrics",
    "persistence_baseline",
    "rollout_metrics",
    "summarise_frames",
]


def _points(name: str, x) -> np.ndarray:
    """Check a point set is a non-empty, finite (N, 3) array, naming it in errors."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    if a.shape[0] == 0:
        raise ValueError(f"{name} is empty: Chamfer distance needs at least one point in each set")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains non-finite coordinates")
    return a


def chamfer_l1(pred: np.ndarray, truth: np.ndarray) -> float:
    """Symmetric Chamfer-L1 between point sets ``pred`` (N, 3) and ``truth`` (M, 3).

    Convention: ``(mean_p min_t |p - t| + mean_t min_p |t - p|) / 2``, with
    ``|.|`` the Euclidean distance (not squared) and means (not sums), so the
    value is in scene units and does not grow with the number of points. The
    two directions are averaged so that neither a prediction that covers only
    part of the truth (accuracy) nor one that sprays points everywhere
    (completeness) scores well. Raises ValueError when either set is empty.
    """
    p = _points("pred", pred)
    t = _points("truth", truth)
    d_pt, _ = cKDTree(t).query(p, k=1)
    d_tp, _ = cKDTree(p).query(t, k=1)
    return float((d_pt.mean() + d_tp.mean()) / 2.0)


def abs_rel(pred_depth: np.ndarray, truth_depth: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Mean ``|p - t| / t`` over pixels with truth depth ``t > 0`` (and ``valid``).

    Relative error makes near and far pixels comparable. Pixels with ``t <= 0``
    or non-finite ``t`` carry no depth (holes, behind the camera) and are left
    out; ``pred_depth`` is the camera-frame z of the predicted pointmap (see
    ``depth_from_xyz``). Raises ValueError on shape mismatch, when no pixel is
    left, or when the prediction is non-finite on a scored pixel.
    """
    p = np.asarray(pred_depth, dtype=np.float64)
    t = np.asarray(truth_depth, dtype=np.float64)
    if p.shape != t.shape:
        raise ValueError(f"pred_depth must have the shape of truth_depth {t.shape}, got {p.shape}")
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(t) & (t > 0)
    if valid is not None:
        v = np.asarray(valid)
        if v.shape != t.shape:
            raise ValueError(f"valid must have the shape of truth_depth {t.shape}, got {v.shape}")
        keep &= v.astype(bool)
    if not keep.any():
        raise ValueError("abs_rel: no pixel with truth_depth > 0 (and valid) to score")
    pk, tk = p[keep], t[keep]
    if not np.isfinite(pk).all():
        raise ValueError("pred_depth is non-finite on scored pixels")
    return float(np.mean(np.abs(pk - tk) / tk))


def _world2cam(world2cam) -> np.ndarray:
    m = np.asarray(world2cam, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"world2cam must have shape (4, 4), got {m.shape}")
    return m


def depth_from_xyz(xyz: np.ndarray, world2cam: np.ndarray) -> np.ndarray:
    """Camera-frame z (OpenCV axes: x right, y down, z forward) of a world pointmap.

    ``xyz`` is (H, W, 3) in the world frame; ``world2cam`` maps homogeneous
    world points to the camera frame. Only the third row is needed, so this
    is the depth a pinhole camera would have rendered for those points.
    """
    a = np.asarray(xyz, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"xyz must have shape (H, W, 3), got {a.shape}")
    m = _world2cam(world2cam)
    return a @ m[2, :3] + m[2, 3]


@dataclass(frozen=True)
class FrameMetrics:
    """Scores of one rollout frame; kept per frame so a caller can see where a rollout drifts.

    ``n_pixels`` is how many pixels were eligible (valid, in ``mask``),
    ``n_points`` how many of them were sampled for Chamfer. ``abs_rel`` is NaN
    when no eligible pixel has positive truth depth.
    """

    frame: int
    chamfer_l1: float
    abs_rel: float
    n_pixels: int
    n_points: int


def _rollout(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 4 or a.shape[3] != 3:
        raise ValueError(f"{name} must have shape (T, H, W, 3), got {a.shape}")
    return a


def _frame_mask(name: str, m, shape: tuple[int, ...]) -> np.ndarray | None:
    if m is None:
        return None
    a = np.asarray(m)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape (T, H, W) = {shape}, got {a.shape}")
    return a.astype(bool)


def frame_metrics(
    pred_xyz: np.ndarray,
    truth_xyz: np.ndarray,
    world2cam: np.ndarray,
    truth_valid: np.ndarray | None,
    mask: np.ndarray | None = None,
    n_points: int = 2048,
    seed: int = 0,
    skip_first: bool = True,
) -> list[FrameMetrics]:
    """Per-frame scores behind ``rollout_metrics`` (same arguments).

    Frames with no eligible pixel (e.g. the masked region is out of view)
    are left out of the list rather than scored as zero.
    """
    pred = _rollout("pred_xyz", pred_xyz)
    truth = _rollout("truth_xyz", truth_xyz)
    if pred.shape != truth.shape:
        raise ValueError(f"pred_xyz must have the shape of truth_xyz {truth.shape}, got {pred.shape}")
    m = _world2cam(world2cam)
    if int(n_points) < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    thw = truth.shape[:3]
    valid = _frame_mask("truth_valid", truth_valid, thw)
    region = _frame_mask("mask", mask, thw)

    eligible = np.isfinite(truth).all(axis=-1)
    if valid is not None:
        eligible &= valid
    if region is not None:
        eligible &= region

    out: list[FrameMetrics] = []
    for t in range(1 if skip_first else 0, thw[0]):
        idx = np.flatnonzero(eligible[t])
        if idx.size == 0:
            continue
        if idx.size > n_points:
            # One generator per (seed, frame): a frame's sample does not depend on
            # which other frames were scored (skip_first, T).
            rng = np.random.default_rng([int(seed), t])
            idx = np.sort(rng.choice(idx, size=int(n_points), replace=False))
        # The same pixels for both sets, so a perfect prediction scores exactly 0.
        tp = truth[t].reshape(-1, 3)[idx]
        pp = pred[t].reshape(-1, 3)[idx]
        if not np.isfinite(pp).all():
            raise ValueError(f"pred_xyz is non-finite on scored pixels of frame {t}")
        cd = chamfer_l1(pp, tp)

        td = depth_from_xyz(truth[t], m)
        pd = depth_from_xyz(pred[t], m)
        with np.errstate(invalid="ignore"):
            has_depth = eligible[t] & (td > 0)
        ar = abs_rel(pd, td, eligible[t]) if has_depth.any() else float("nan")
        out.append(FrameMetrics(frame=t, chamfer_l1=cd, abs_rel=ar, n_pixels=int(eligible[t].sum()), n_points=idx.size))
    return out


def rollout_metrics(
    pred_xyz: np.ndarray,
    truth_xyz: np.ndarray,
    world2cam: np.ndarray,
    truth_valid: np.ndarray | None,
    mask: np.ndarray | None = None,
    n_points: int = 2048,
    seed: int = 0,
    skip_first: bool = True,
) -> dict:
    """Score a predicted rollout against ground truth, averaged over frames.

    Per frame, up to ``n_points`` pixels are drawn (deterministically from
    ``seed``) among those that are valid in the truth (``truth_valid`` and
    finite) and, when ``mask`` is given, inside it: a mask evaluates one region,
    such as the robot, and the prediction is read at the same pixels. Chamfer-L1
    uses the sampled points; AbsRel uses every eligible pixel of the
    camera-frame depth. Frame 0 is the conditioning frame and is skipped when
    ``skip_first``. Returns ``{"chamfer_l1", "abs_rel", "frames"}`` where
    ``frames`` counts the frames scored; with none, both means are NaN.
    """
    return summarise_frames(frame_metrics(pred_xyz, truth_xyz, world2cam, truth_valid, mask, n_points, seed,
                                          skip_first))


def summarise_frames(per: list[FrameMetrics]) -> dict:
    """``frame_metrics``' list -> ``rollout_metrics``' dict (for a caller that also wants the frames)."""
    if not per:
        return {"chamfer_l1": float("nan"), "abs_rel": float("nan"), "frames": 0}
    ars = [f.abs_rel for f in per if not np.isnan(f.abs_rel)]
    return {
        "chamfer_l1": float(np.mean([f.chamfer_l1 for f in per])),
        "abs_rel": float(np.mean(ars)) if ars else float("nan"),
        "frames": len(per),
    }


def persistence_baseline(truth_xyz: np.ndarray) -> np.ndarray:
    """Predict frame 0's pointmap for every frame: the "nothing moves" baseline.

    A 4D model that cannot beat this has learned nothing about motion.
    """
    a = _rollout("truth_xyz", truth_xyz)
    if a.shape[0] == 0:
        raise ValueError(f"truth_xyz must have at least one frame, got {a.shape}")
    return np.repeat(a[:1], a.shape[0], axis=0)
