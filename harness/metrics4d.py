"""Metrics that compare a predicted 4D rollout with ground truth (4DNeX-style), in one place.

A rollout is a sequence of per-frame pointmaps, ``(T, H, W, 3)`` in the world
frame, seen by one fixed camera ``world2cam``, and optionally its RGB video
``(T, H, W, 3)`` uint8. Geometry is scored with the symmetric Chamfer-L1
distance between per-frame point sets, depth with AbsRel and the delta
accuracies of the camera-frame z (optionally after a per-frame scale / shift
alignment), appearance with PSNR and SSIM (scikit-image), and a set of videos
with FVD (the standard TorchScript I3D, only when the user has a local copy).
Frame 0 is the conditioning frame a model is given, so by default it is not
scored. ``persistence_baseline`` (repeat frame 0) is the floor a 4D model has
to beat: a static scene already scores perfectly.

``CONVENTIONS`` states each metric's convention in one sentence, for table
captions; ``score_rollout`` returns the key names the results tables read
(``harness/tables/metric_grid.py``).
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "CONVENTIONS",
    "DEPTH_ALIGN_MODES",
    "FrameMetrics",
    "I3D_ENV",
    "PSNR_CAP_DB",
    "abs_rel",
    "align_depth",
    "chamfer_l1",
    "delta_accuracy",
    "depth_from_xyz",
    "depth_metrics",
    "frame_metrics",
    "frechet_distance",
    "fvd",
    "i3d_features",
    "i3d_path",
    "load_i3d",
    "persistence_baseline",
    "psnr",
    "rollout_metrics",
    "score_frames",
    "score_rollout",
    "ssim",
    "summarise_frames",
    "summarise_scores",
]

# PSNR of a frame equal to its truth is infinite; it is capped here so that means over frames and
# rollouts stay finite. A uint8 frame's largest finite PSNR is 20 log10(255) + 10 log10(3 H W), about
# 89 dB at 64 x 64 and 100 dB at 224 x 224, so the cap only clips (near-)exact frames of small videos.
PSNR_CAP_DB = 100.0
RGB_DATA_RANGE = 255.0            # uint8 RGB
SSIM_SIGMA = 1.5                  # Wang et al. 2004: Gaussian window, sigma 1.5, 11 taps
SSIM_WIN = 11
DEPTH_ALIGN_MODES = ("none", "median", "lstsq")
DELTA_BASE = 1.25                 # delta_k: max(p / t, t / p) < 1.25 ** k
I3D_ENV = "HARNESS_I3D"           # path of a local i3d_torchscript.pt, for FVD
I3D_SIZE = 224                    # the I3D's input frames, pixels

# One sentence per metric, for table captions and result notes.
CONVENTIONS = {
    "psnr": (f"PSNR (dB) on uint8 RGB with data_range 255, computed per frame and averaged over frames; a frame "
             f"equal to its truth counts {PSNR_CAP_DB:g} dB (the cap) instead of infinity"),
    "ssim": ("SSIM with Wang et al.'s Gaussian window (11 taps, sigma 1.5, population covariances, K1 0.01, "
             "K2 0.03), data_range 255, per RGB channel then averaged over channels, the map averaged without a "
             "5-pixel border (scikit-image), per frame then averaged over frames"),
    "fvd": ("Frechet distance between Gaussians fitted to the features of the standard TorchScript I3D "
            "(i3d_torchscript.pt of StyleGAN-V and the common FVD code) of the predicted and the true videos, "
            "frames resized to 224 x 224 bilinear and scaled to [-1, 1]; missing when no local I3D is given"),
    "absrel": ("mean |d - d*| / d* of the camera-frame depth (z) over valid pixels with d* > 0, per frame then "
               "averaged over frames"),
    "delta": ("delta_k (k = 1, 2, 3): fraction of valid pixels with max(d / d*, d* / d) < 1.25^k; a non-positive "
              "predicted depth is a miss"),
    "depth_align": ("depth aligned per frame on its valid pixels before AbsRel / delta: none; median (d * "
                    "median(d*) / median(d)); or lstsq (the least-squares scale and shift)"),
    "chamfer_l1": ("symmetric Chamfer-L1, the mean of accuracy and completeness (Euclidean, not squared, means "
                   "not sums) over up to 2048 valid pixels drawn per frame, the same pixels in both pointmaps, "
                   "in scene units, per frame then averaged over frames"),
    "frames": "frame 0 is the conditioning frame a model is given and is not scored",
}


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
    p, t, keep = _depth_pair(pred_depth, truth_depth, valid, names=("pred_depth", "truth_depth", "valid"))
    pk, tk = p[keep], t[keep]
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


def _eligible(truth: np.ndarray, valid: np.ndarray | None, region: np.ndarray | None) -> np.ndarray:
    """Pixels (T, H, W) that are scored: a finite true point, valid in the truth, inside the region."""
    eligible = np.isfinite(truth).all(axis=-1)
    if valid is not None:
        eligible &= valid
    if region is not None:
        eligible &= region
    return eligible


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

    eligible = _eligible(truth, valid, region)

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


# --- RGB: PSNR and SSIM (scikit-image) ---------------------------------------------


def _rgb(name: str, x, allow_single: bool = True) -> np.ndarray:
    """Check an RGB video (T, H, W, 3) or a frame (H, W, 3) is uint8; return it as (T, H, W, 3)."""
    if x is None:
        raise ValueError(f"{name} is None: give the uint8 RGB video (T, H, W, 3)")
    a = np.asarray(x)
    if a.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8 RGB (0-255), got dtype {a.dtype}; for floats in [0, 1] pass "
                         f"(x * 255).round().clip(0, 255).astype(np.uint8)")
    if allow_single and a.ndim == 3 and a.shape[-1] == 3:
        return a[None]
    if a.ndim != 4 or a.shape[-1] != 3:
        shapes = "(T, H, W, 3) or (H, W, 3)" if allow_single else "(T, H, W, 3)"
        raise ValueError(f"{name} must have shape {shapes}, got {a.shape}")
    return a


def _rgb_pair(pred, truth, skip_first: bool, names=("pred", "truth")) -> tuple[np.ndarray, np.ndarray]:
    """The frames of ``pred`` and ``truth`` to score: a single frame as it is, a video without frame 0."""
    single = np.ndim(pred) == 3
    p, t = _rgb(names[0], pred), _rgb(names[1], truth)
    if p.shape != t.shape:
        raise ValueError(f"{names[0]} must have the shape of {names[1]} {t.shape}, got {p.shape}")
    if p.shape[0] == 0:
        raise ValueError(f"{names[0]} has no frame to score, got shape {p.shape}")
    if skip_first and not single:
        if p.shape[0] < 2:
            raise ValueError(f"{names[0]} has {p.shape[0]} frame and skip_first=True skips frame 0 (the "
                             f"conditioning frame): nothing is left to score; pass skip_first=False")
        p, t = p[1:], t[1:]
    return p, t


def _psnr_frame(pred: np.ndarray, truth: np.ndarray) -> float:
    if np.array_equal(pred, truth):
        return PSNR_CAP_DB  # skimage would return inf (and warn about the division by zero)
    from skimage.metrics import peak_signal_noise_ratio

    return min(PSNR_CAP_DB, float(peak_signal_noise_ratio(truth, pred, data_range=RGB_DATA_RANGE)))


def _ssim_frame(pred: np.ndarray, truth: np.ndarray) -> float:
    if min(truth.shape[:2]) < SSIM_WIN:
        raise ValueError(f"SSIM's {SSIM_WIN}-pixel window needs frames of at least {SSIM_WIN} x {SSIM_WIN}, "
                         f"got {truth.shape[0]} x {truth.shape[1]}")
    from skimage.metrics import structural_similarity

    return float(structural_similarity(truth, pred, data_range=RGB_DATA_RANGE, channel_axis=-1,
                                       gaussian_weights=True, sigma=SSIM_SIGMA, use_sample_covariance=False,
                                       win_size=SSIM_WIN))


def psnr(pred: np.ndarray, truth: np.ndarray, skip_first: bool = True) -> float:
    """PSNR (dB) of an RGB video ``pred`` against ``truth``, both (T, H, W, 3) uint8, or one frame (H, W, 3).

    Convention (``CONVENTIONS["psnr"]``): ``skimage.metrics.peak_signal_noise_ratio`` with data_range 255,
    computed per frame and then averaged over frames (not the PSNR of the pooled MSE). A frame equal to
    its truth scores ``PSNR_CAP_DB`` (100 dB) instead of infinity, and no frame scores above it, so means
    stay finite. Frame 0 of a video is the conditioning frame and is skipped when ``skip_first``; a single
    frame is scored as it is. Raises ValueError on a dtype other than uint8, a shape other than
    (T, H, W, 3) / (H, W, 3), or ``pred`` and ``truth`` of different shapes.
    """
    p, t = _rgb_pair(pred, truth, skip_first)
    return float(np.mean([_psnr_frame(a, b) for a, b in zip(p, t)]))


def ssim(pred: np.ndarray, truth: np.ndarray, skip_first: bool = True) -> float:
    """SSIM of an RGB video ``pred`` against ``truth``, both (T, H, W, 3) uint8, or one frame (H, W, 3).

    Convention (``CONVENTIONS["ssim"]``): Wang et al.'s SSIM through
    ``skimage.metrics.structural_similarity`` with its Gaussian window (``gaussian_weights=True``,
    sigma 1.5, 11 taps, ``use_sample_covariance=False``), data_range 255, ``channel_axis=-1`` (each RGB
    channel, then their mean); scikit-image averages the SSIM map without the 5-pixel border the window
    does not fit in. Per frame, then the mean over frames; frame 0 of a video is skipped when
    ``skip_first``. Frames must be at least 11 x 11. Raises ValueError like ``psnr``.
    """
    p, t = _rgb_pair(pred, truth, skip_first)
    return float(np.mean([_ssim_frame(a, b) for a, b in zip(p, t)]))


# --- depth: alignment, AbsRel, delta accuracies ----------------------------------


def _depth_pair(pred, truth, valid, names=("pred", "truth", "valid")) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Float depth maps and the pixels scored on them: finite truth > 0, in ``valid``, finite prediction."""
    p = np.asarray(pred, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    if p.shape != t.shape:
        raise ValueError(f"{names[0]} must have the shape of {names[1]} {t.shape}, got {p.shape}")
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(t) & (t > 0)
    if valid is not None:
        v = np.asarray(valid)
        if v.shape != t.shape:
            raise ValueError(f"{names[2]} must have the shape of {names[1]} {t.shape}, got {v.shape}")
        keep &= v.astype(bool)
    if not keep.any():
        raise ValueError(f"no pixel with {names[1]} > 0 (and {names[2]}) to score")
    if not np.isfinite(p[keep]).all():
        raise ValueError(f"{names[0]} is non-finite on scored pixels")
    return p, t, keep


def _check_mode(name: str, mode: str) -> str:
    if mode not in DEPTH_ALIGN_MODES:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, DEPTH_ALIGN_MODES))}, got {mode!r}")
    return mode


def align_depth(pred: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None,
                mode: str = "none") -> np.ndarray:
    """``pred`` depth (H, W) aligned to ``truth`` on the scored pixels, applied to the whole map.

    The scored pixels are those with finite ``truth > 0`` (and ``valid``), as in ``abs_rel``. Modes
    (``DEPTH_ALIGN_MODES``): ``"none"`` returns a float copy of ``pred`` (metric depth); ``"median"``
    scales by ``median(truth) / median(pred)`` (scale-ambiguous models, e.g. monocular); ``"lstsq"``
    applies the closed-form least-squares scale and shift ``s * pred + b`` (affine-invariant models). A ``pred``
    constant on the scored pixels has no least-squares scale: it becomes the mean of ``truth`` there
    (``s = 0``). Raises ValueError on an unknown mode (listing the modes), mismatched shapes, no scored
    pixel, a non-finite ``pred`` on them, or, for ``"median"``, a predicted median that is not positive.
    """
    _check_mode("mode", mode)
    p, t, keep = _depth_pair(pred, truth, valid)
    if mode == "none":
        return p.copy()
    pk, tk = p[keep], t[keep]
    if mode == "median":
        mp = float(np.median(pk))
        if not mp > 0:
            raise ValueError(f"median alignment needs a positive median of pred on the scored pixels, got {mp}")
        return p * (float(np.median(tk)) / mp)
    # Centred normal equations of min_{s,b} |s p + b - t|^2.
    dp, dt = pk - pk.mean(), tk - tk.mean()
    var = float(dp @ dp)
    s = float(dp @ dt) / var if var > 0 else 0.0
    return s * p + (tk.mean() - s * pk.mean())


def delta_accuracy(pred: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None,
                   threshold: float = DELTA_BASE) -> float:
    """Fraction of scored pixels with ``max(pred / truth, truth / pred) < threshold``.

    ``delta1 / delta2 / delta3`` use ``threshold = 1.25 ** k`` for k = 1, 2, 3. Scored pixels are those
    with finite ``truth > 0`` (and ``valid``); a predicted depth ``<= 0`` there is a miss (no ratio), not
    an error. Raises ValueError when ``threshold <= 1``, on mismatched shapes, with no scored pixel, or
    on a non-finite ``pred`` on a scored pixel.
    """
    if not float(threshold) > 1.0:
        raise ValueError(f"threshold must be > 1 (e.g. 1.25 ** k), got {threshold}")
    p, t, keep = _depth_pair(pred, truth, valid)
    pk, tk = p[keep], t[keep]
    pos = pk > 0
    ratio = np.full(pk.shape, np.inf)
    ratio[pos] = np.maximum(pk[pos] / tk[pos], tk[pos] / pk[pos])
    return float(np.mean(ratio < threshold))


def depth_metrics(pred_depth: np.ndarray, truth_depth: np.ndarray, valid: np.ndarray | None = None,
                  align: str = "none") -> dict:
    """AbsRel and delta1-3 of one frame's depth, after ``align_depth(..., mode=align)``.

    Returns ``{"absrel", "delta1", "delta2", "delta3"}`` (the tables' names). Pixels with truth ``<= 0``
    or non-finite are left out (``abs_rel``); the alignment is fitted on the same pixels. Raises
    ValueError as ``align_depth`` does (``align`` not in ``DEPTH_ALIGN_MODES``, shapes, no pixel).
    """
    _check_mode("align", align)
    names = ("pred_depth", "truth_depth", "valid")
    _depth_pair(pred_depth, truth_depth, valid, names)  # errors name these arguments
    a = align_depth(pred_depth, truth_depth, valid, align)
    out = {"absrel": abs_rel(a, truth_depth, valid)}
    for k in (1, 2, 3):
        out[f"delta{k}"] = delta_accuracy(a, truth_depth, valid, DELTA_BASE ** k)
    return out


# --- one rollout: every metric, per frame and averaged ----------------------------

_RGB_KEYS = ("psnr", "ssim")
_GEOMETRY_KEYS = ("absrel", "delta1", "delta2", "delta3", "chamfer_l1", "chamfer_l1_robot", "absrel_robot")


def _score_keys(rgb: bool, xyz: bool) -> tuple[str, ...]:
    return (_RGB_KEYS if rgb else ()) + (_GEOMETRY_KEYS if xyz else ())


def _geometry_frames(pred_xyz, truth_xyz, world2cam, truth_valid, robot_mask, align, n_points, seed,
                     skip_first) -> dict[int, dict]:
    """Depth and Chamfer scores of each frame in range, NaN where a frame has no pixel to score."""
    pred = _rollout("pred_xyz", pred_xyz)
    truth = _rollout("truth_xyz", truth_xyz)
    # frame_metrics checks shapes, world2cam and n_points, and draws the Chamfer pixels.
    whole = {f.frame: f.chamfer_l1 for f in frame_metrics(pred, truth, world2cam, truth_valid, None, n_points,
                                                          seed, skip_first)}
    robot = _frame_mask("robot_mask", robot_mask, truth.shape[:3])
    on_robot = ({} if robot is None else
                {f.frame: f.chamfer_l1 for f in frame_metrics(pred, truth, world2cam, truth_valid, robot,
                                                              n_points, seed, skip_first)})
    m = _world2cam(world2cam)
    eligible = _eligible(truth, _frame_mask("truth_valid", truth_valid, truth.shape[:3]), None)
    first = 1 if skip_first else 0
    bad = [t for t in range(first, truth.shape[0]) if not np.isfinite(pred[t][eligible[t]]).all()]
    if bad:
        raise ValueError(f"pred_xyz is non-finite on valid pixels of frame(s) {bad[:5]}")
    nan = float("nan")
    out = {}
    for t in range(first, truth.shape[0]):
        row = dict.fromkeys(_GEOMETRY_KEYS, nan)
        row["chamfer_l1"] = whole.get(t, nan)
        row["chamfer_l1_robot"] = on_robot.get(t, nan)
        td, pd = depth_from_xyz(truth[t], m), depth_from_xyz(pred[t], m)
        with np.errstate(invalid="ignore"):
            has_depth = eligible[t] & (td > 0)
        if has_depth.any():
            # Aligned on the whole frame, so the robot's pixels cannot hide a wrong scale of the scene.
            a = align_depth(pd, td, eligible[t], align)
            row.update(depth_metrics(a, td, eligible[t], "none"))
            if robot is not None and (has_depth & robot[t]).any():
                row["absrel_robot"] = abs_rel(a, td, eligible[t] & robot[t])
        out[t] = row
    return out


def score_frames(pred_rgb, truth_rgb, pred_xyz, truth_xyz, world2cam, truth_valid, robot_mask=None,
                 align: str = "none", n_points: int = 2048, seed: int = 0, skip_first: bool = True) -> list[dict]:
    """Per-frame scores behind ``score_rollout`` (same arguments): one dict per frame in range.

    Each dict has ``"frame"`` and ``score_rollout``'s metric keys for that frame, NaN where the frame has
    nothing to score (no valid pixel, no robot pixel); ``summarise_scores`` averages them.
    """
    _check_mode("align", align)
    if pred_rgb is None and pred_xyz is None:
        raise ValueError("pred_rgb and pred_xyz are both None: nothing to score")
    rgb = None
    if pred_rgb is not None:
        if truth_rgb is None:
            raise ValueError("truth_rgb is None: PSNR / SSIM of pred_rgb need the true video")
        rgb = _rgb("pred_rgb", pred_rgb, allow_single=False), _rgb("truth_rgb", truth_rgb, allow_single=False)
        if rgb[0].shape != rgb[1].shape:
            raise ValueError(f"pred_rgb must have the shape of truth_rgb {rgb[1].shape}, got {rgb[0].shape}")
    geo = None
    if pred_xyz is not None:
        if truth_xyz is None or world2cam is None:
            raise ValueError("pred_xyz needs truth_xyz and world2cam (depth and Chamfer are scored against them)")
        n_xyz = _rollout("pred_xyz", pred_xyz).shape[0]
        if rgb is not None and n_xyz != len(rgb[0]):
            raise ValueError(f"pred_rgb has {len(rgb[0])} frames but pred_xyz has {n_xyz}: a rollout has as many "
                             f"RGB frames as pointmaps")
        geo = _geometry_frames(pred_xyz, truth_xyz, world2cam, truth_valid, robot_mask, align, n_points, seed,
                               skip_first)
    n_frames = len(rgb[0]) if rgb is not None else n_xyz
    out = []
    for t in range(1 if skip_first else 0, n_frames):
        row: dict = {"frame": t}
        if rgb is not None:
            row["psnr"] = _psnr_frame(rgb[0][t], rgb[1][t])
            row["ssim"] = _ssim_frame(rgb[0][t], rgb[1][t])
        if geo is not None:
            row.update(geo[t])
        out.append(row)
    return out


def summarise_scores(per: list[dict], keys: Sequence[str] | None = None) -> dict:
    """``score_frames``' list -> ``score_rollout``'s dict: each metric's mean over the frames that have it.

    ``keys`` are the metrics to report (default: those of the first frame); a metric no frame has is NaN.
    ``frames`` counts the frames in ``per``.
    """
    if keys is None:
        keys = [k for k in (per[0] if per else {}) if k != "frame"]
    out = {}
    for k in keys:
        vals = [r[k] for r in per if not math.isnan(r[k])]
        out[k] = float(np.mean(vals)) if vals else float("nan")
    out["frames"] = len(per)
    return out


def score_rollout(pred_rgb, truth_rgb, pred_xyz, truth_xyz, world2cam, truth_valid, robot_mask=None,
                  align: str = "none", n_points: int = 2048, seed: int = 0, skip_first: bool = True) -> dict:
    """Every per-rollout metric of a predicted rollout, per frame then the mean over frames.

    ``pred_rgb`` / ``truth_rgb``: (T, H, W, 3) uint8 videos -> ``psnr``, ``ssim`` (``psnr`` / ``ssim``'s
    conventions). ``pred_xyz`` / ``truth_xyz``: (T, H, W, 3) world pointmaps seen by ``world2cam``,
    ``truth_valid`` (T, H, W) or None -> ``absrel``, ``delta1``, ``delta2``, ``delta3`` of the
    camera-frame depth after ``align`` (``align_depth``'s modes, fitted per frame on the valid pixels)
    and ``chamfer_l1`` of the pointmaps as given (``frame_metrics``: up to ``n_points`` valid pixels
    drawn per frame from ``seed``, the same pixels in both); ``chamfer_l1_robot`` and ``absrel_robot``
    on the pixels of ``robot_mask`` (T, H, W) alone (depth aligned on the whole frame), NaN without a
    mask or when the robot is never in view. ``frames``: the frames in range (frame 0, the
    conditioning frame, skipped when ``skip_first``); a metric is averaged over the frames that have
    pixels for it. With ``align="none"``, ``absrel`` / ``chamfer_l1`` equal ``rollout_metrics``'.

    A model without a pointmap output passes ``pred_xyz=None``: the depth and geometry keys are then
    absent (not 0, not NaN), and the tables show them as missing; likewise ``pred_rgb=None`` leaves out
    ``psnr`` and ``ssim``. FVD is a distance between sets of videos, not a per-rollout score: see ``fvd``.
    """
    per = score_frames(pred_rgb, truth_rgb, pred_xyz, truth_xyz, world2cam, truth_valid, robot_mask, align,
                       n_points, seed, skip_first)
    return summarise_scores(per, _score_keys(pred_rgb is not None, pred_xyz is not None))


# --- FVD: Frechet distance of I3D features ----------------------------------------


def _features(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"{name} must have shape (N, D), got {a.shape}")
    if a.shape[0] < 2:
        raise ValueError(f"{name} has {a.shape[0]} row(s): a covariance needs at least 2 feature vectors")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains non-finite values")
    return a


def frechet_distance(feats_a: np.ndarray, feats_b: np.ndarray) -> float:
    """Frechet distance between Gaussians fitted to two feature sets (N, D) and (M, D).

    ``|mu_a - mu_b|^2 + tr(C_a + C_b - 2 (C_a C_b)^(1/2))`` with the sample means and covariances
    (``ddof=1``) and ``scipy.linalg.sqrtm``, whose real part is taken (rounding leaves a tiny imaginary
    part). If the square root is not finite (singular covariances), it is retried with 1e-6 added to both
    diagonals. Rounding below 0 is clipped to 0. FVD is this distance on I3D features (``fvd``); it
    depends on N, so compare values at equal set sizes. Raises ValueError with fewer than 2 rows, on
    non-finite values, or when the two sets' D differ.
    """
    from scipy.linalg import sqrtm

    a, b = _features("feats_a", feats_a), _features("feats_b", feats_b)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"feats_b must have the feature size D of feats_a ({a.shape[1]}), got {b.shape[1]}")
    mu = a.mean(axis=0) - b.mean(axis=0)
    ca = np.atleast_2d(np.cov(a, rowvar=False, ddof=1))
    cb = np.atleast_2d(np.cov(b, rowvar=False, ddof=1))
    root = sqrtm(ca @ cb)
    if not np.isfinite(root).all():
        eps = 1e-6 * np.eye(ca.shape[0])
        root = sqrtm((ca + eps) @ (cb + eps))
    d = float(mu @ mu + np.trace(ca) + np.trace(cb) - 2.0 * np.trace(np.real(root)))
    return max(d, 0.0)


_I3D_HOWTO = ("FVD needs the standard TorchScript I3D, `i3d_torchscript.pt` (the Kinetics-400 I3D that "
              "StyleGAN-V and the common FVD implementations load). It cannot be downloaded on this machine: "
              f"copy the file here and pass its path, or set {I3D_ENV}=/path/to/i3d_torchscript.pt.")


def i3d_path(explicit: str | os.PathLike | None = None) -> Path | None:
    """Where the I3D for FVD is: ``explicit``, else the ``HARNESS_I3D`` environment variable, else None.

    None means FVD is not computed (the key stays absent, the table shows it missing); no other
    network is ever substituted. A path given that does not exist raises ValueError naming it and
    saying how to get the model.
    """
    if explicit is not None:
        src, path = "the I3D path given", Path(explicit)
    elif os.environ.get(I3D_ENV):
        src, path = I3D_ENV, Path(os.environ[I3D_ENV])
    else:
        return None
    if not path.is_file():
        raise ValueError(f"{src}, {str(path)!r}, is not a file. {_I3D_HOWTO}")
    return path


def load_i3d(path: str | os.PathLike):
    """The TorchScript I3D at ``path`` (``torch.jit.load``, on the CPU), in eval mode."""
    import torch

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"I3D path {str(p)!r} is not a file. {_I3D_HOWTO}")
    with warnings.catch_warnings():
        # torch deprecates TorchScript, but the standard I3D is distributed only as TorchScript.
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.load` is deprecated", category=DeprecationWarning)
        return torch.jit.load(str(p), map_location="cpu").eval()


def _takes_fvd_keywords(model) -> bool:
    """Whether ``model``'s forward accepts ``rescale``, ``resize`` and ``return_features``."""
    want = {"rescale", "resize", "return_features"}
    schema = getattr(getattr(model, "forward", None), "schema", None)
    if schema is not None:  # a TorchScript method
        return want <= {a.name for a in schema.arguments}
    import inspect

    params = inspect.signature(model.forward).parameters
    return want <= set(params) or any(p.kind is p.VAR_KEYWORD for p in params.values())


def i3d_features(model, videos: np.ndarray, batch_size: int = 8) -> np.ndarray:
    """I3D features (N, D) of ``videos`` (N, T, H, W, 3) uint8, with the common FVD code's preprocessing.

    Frames are resized to 224 x 224 (bilinear, ``align_corners=False``), scaled to [-1, 1]
    (``x / 127.5 - 1``) and laid out (N, 3, T, 224, 224); the model is then called as
    ``model(x, rescale=False, resize=False, return_features=True)`` (the preprocessing is done here),
    or as ``model(x)`` when its forward does not take those keywords. Batches of ``batch_size`` videos,
    no gradients, on the model's device.
    """
    import torch
    import torch.nn.functional as F

    v = np.asarray(videos)
    if v.dtype != np.uint8:
        raise ValueError(f"videos must be uint8 RGB (0-255), got dtype {v.dtype}")
    if v.ndim != 5 or v.shape[-1] != 3:
        raise ValueError(f"videos must have shape (N, T, H, W, 3), got {v.shape}")
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    keywords = _takes_fvd_keywords(model)
    try:
        device = next(model.parameters()).device
    except StopIteration:
        device = torch.device("cpu")
    out = []
    with torch.no_grad():
        for i in range(0, len(v), int(batch_size)):
            chunk = torch.from_numpy(np.ascontiguousarray(v[i:i + int(batch_size)])).to(device)
            n, t, h, w, _ = chunk.shape
            x = chunk.reshape(n * t, h, w, 3).permute(0, 3, 1, 2).float()
            x = F.interpolate(x, size=(I3D_SIZE, I3D_SIZE), mode="bilinear", align_corners=False)
            x = (x / 127.5 - 1.0).reshape(n, t, 3, I3D_SIZE, I3D_SIZE).permute(0, 2, 1, 3, 4).contiguous()
            f = model(x, rescale=False, resize=False, return_features=True) if keywords else model(x)
            f = f.detach().to("cpu", torch.float64).reshape(n, -1)
            out.append(f.numpy())
    return np.concatenate(out)


def fvd(pred_videos: np.ndarray, truth_videos: np.ndarray, i3d: str | os.PathLike | None = None) -> float | None:
    """FVD between two sets of videos (N, T, H, W, 3) uint8, or None when no I3D is available.

    The I3D is ``i3d_path(i3d)`` (an explicit path, else ``HARNESS_I3D``); without one FVD is missing
    (None: leave the key out of the results), never computed with another network. Features:
    ``i3d_features``; distance: ``frechet_distance`` (at least 2 videos per set). The videos are scored
    as given: drop the conditioning frame first if it should not count.
    """
    path = i3d_path(i3d)
    if path is None:
        return None
    model = load_i3d(path)
    return frechet_distance(i3d_features(model, pred_videos), i3d_features(model, truth_videos))
