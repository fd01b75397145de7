"""harness.metrics4d's video and depth quality metrics: PSNR / SSIM, aligned depth (AbsRel, delta), the
rollout scorer with the tables' key names, and FVD's Frechet distance and I3D loading path.

Known answers first, then agreement with an independent implementation (torchmetrics for PSNR / SSIM,
a few lines of numpy for delta / AbsRel / Chamfer). The Chamfer / AbsRel basics of ``rollout_metrics``
are in tests/test_metrics4d.py.
"""

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from harness.metrics4d import (
    CONVENTIONS,
    DEPTH_ALIGN_MODES,
    I3D_ENV,
    PSNR_CAP_DB,
    abs_rel,
    align_depth,
    chamfer_l1,
    delta_accuracy,
    depth_metrics,
    frechet_distance,
    fvd,
    i3d_features,
    i3d_path,
    load_i3d,
    psnr,
    rollout_metrics,
    score_frames,
    score_rollout,
    ssim,
    summarise_scores,
)

T, H, W = 4, 24, 32
GEOMETRY_KEYS = {"absrel", "delta1", "delta2", "delta3", "chamfer_l1", "chamfer_l1_robot", "absrel_robot"}


def _video(seed=0, smooth=False, shape=(T, H, W, 3)):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 255, size=shape)
    if smooth:  # natural-image-like: correlated neighbours, so SSIM's structure term matters
        x = gaussian_filter(x, sigma=(0, 2, 2, 0))
        x = (x - x.min()) / (x.max() - x.min()) * 255
    return x.round().astype(np.uint8)


def _noisy(v, scale, seed=1):
    n = np.random.default_rng(seed).normal(scale=scale, size=v.shape)
    return (v + n).round().clip(0, 255).astype(np.uint8)


def _scene(T=T, seed=0):
    """Pointmaps of a wavy surface in front of a camera at the origin looking along +z (world = camera)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rng = np.random.default_rng(seed)
    frames = []
    for t in range(T):
        z = 2.0 + 0.3 * np.sin(u / 5 + t) + 0.1 * rng.uniform(size=(H, W))
        frames.append(np.stack([(u - W / 2) / 30 * z, (v - H / 2) / 30 * z, z], axis=-1))
    return np.stack(frames), np.eye(4)


def _robot_mask(T=T):
    m = np.zeros((T, H, W), dtype=bool)
    m[:, 5:12, 6:15] = True
    return m


# --- PSNR / SSIM: known answers ----------------------------------------------------


def test_identical_video_scores_the_cap_and_one():
    v = _video()
    assert psnr(v, v) == PSNR_CAP_DB
    assert ssim(v, v) == pytest.approx(1.0, abs=1e-12)
    assert psnr(v[0], v[0]) == PSNR_CAP_DB  # one frame (H, W, 3)


@pytest.mark.parametrize("shift", [1, 5, 10, -20])
def test_uniform_shift_has_the_closed_form_psnr(shift):
    # Values kept away from 0 / 255 so the shift is not clipped: MSE = shift^2 exactly.
    v = (np.random.default_rng(2).integers(30, 220, size=(T, H, W, 3))).astype(np.uint8)
    pred = (v.astype(int) + shift).astype(np.uint8)
    assert psnr(pred, v) == pytest.approx(20 * math.log10(255 / abs(shift)), abs=1e-9)
    assert psnr(pred[1], v[1]) == pytest.approx(20 * math.log10(255 / abs(shift)), abs=1e-9)


def test_skip_first_drops_the_conditioning_frame():
    v = _video()
    pred = v.copy()
    pred[0] = 255 - pred[0]  # only frame 0 is wrong
    assert psnr(pred, v) == PSNR_CAP_DB and ssim(pred, v) == pytest.approx(1.0)
    assert psnr(pred, v, skip_first=False) < PSNR_CAP_DB and ssim(pred, v, skip_first=False) < 0.8


def test_psnr_is_a_mean_over_frames_of_per_frame_psnr():
    v = _video()
    pred = v.copy()
    pred[1] = (v[1].astype(int) + 0).astype(np.uint8)
    pred[2] = np.clip(v[2].astype(int) + 4, 0, 255).astype(np.uint8)
    pred[3] = _noisy(v[3], 8.0)
    per = [psnr(pred[t], v[t]) for t in (1, 2, 3)]
    assert per[0] == PSNR_CAP_DB
    assert psnr(pred, v) == pytest.approx(np.mean(per))


# --- PSNR / SSIM: against torchmetrics -----------------------------------------


def _torch_nchw(x):
    import torch

    return torch.from_numpy(x.astype(np.float64)).permute(0, 3, 1, 2)


@pytest.mark.parametrize("smooth", [False, True])
def test_psnr_matches_torchmetrics(smooth):
    tm = pytest.importorskip("torchmetrics.functional.image")
    truth = _video(3, smooth)
    pred = _noisy(truth, 12.0)
    # torchmetrics' default pools the MSE over the whole batch; ours is the mean of per-frame PSNR,
    # which torchmetrics gives with dim=(1, 2, 3) and no reduction. It rounds through float32 (1e-7).
    ref = tm.peak_signal_noise_ratio(_torch_nchw(pred[1:]), _torch_nchw(truth[1:]), data_range=255.0,
                                     dim=(1, 2, 3), reduction="none")
    assert psnr(pred, truth) == pytest.approx(float(ref.mean()), rel=1e-6)


@pytest.mark.parametrize("smooth", [False, True])
def test_ssim_matches_torchmetrics_on_the_interior(smooth):
    tm = pytest.importorskip("torchmetrics.functional.image")
    truth = _video(4, smooth)
    pred = _noisy(truth, 20.0, seed=5)
    # Border convention: scikit-image filters with scipy's 'reflect' (edge repeated) and averages the
    # SSIM map without the 5-pixel border; torchmetrics pads with torch's 'reflect' (edge not repeated)
    # and averages the whole map. Inside the border neither touches padding, so the comparable quantity
    # is torchmetrics' full SSIM map cropped by 5 pixels, averaged over channels and pixels, then frames.
    _, full = tm.structural_similarity_index_measure(
        _torch_nchw(pred[1:]), _torch_nchw(truth[1:]), gaussian_kernel=True, sigma=1.5, kernel_size=11,
        data_range=255.0, k1=0.01, k2=0.03, return_full_image=True)
    ref = float(full[..., 5:-5, 5:-5].mean(dim=(1, 2, 3)).mean())
    ours = ssim(pred, truth)
    assert ours == pytest.approx(ref, rel=1e-9)  # both float64: they agree to rounding
    assert 0.05 < ours < 0.99  # a real comparison, not two saturated values


def test_ssim_ranks_noise_levels():
    truth = _video(6, smooth=True)
    s = [ssim(_noisy(truth, k), truth) for k in (2.0, 10.0, 40.0)]
    assert s[0] > s[1] > s[2]


# --- PSNR / SSIM: bad input ----------------------------------------------------


def test_rgb_bad_input_names_the_argument():
    v = _video()
    with pytest.raises(ValueError, match=r"pred must be uint8.*float64"):
        psnr(v.astype(np.float64), v)
    with pytest.raises(ValueError, match=r"truth must be uint8"):
        ssim(v, v.astype(np.float32))
    with pytest.raises(ValueError, match=r"pred must have the shape of truth \(4, 24, 32, 3\), got \(3, 24, 32, 3\)"):
        psnr(v[:3], v)
    with pytest.raises(ValueError, match=r"pred must have shape \(T, H, W, 3\) or \(H, W, 3\), got \(4, 24, 32\)"):
        psnr(v[..., 0], v[..., 0])
    with pytest.raises(ValueError, match="skip_first"):
        psnr(v[:1], v[:1])
    with pytest.raises(ValueError, match="11 x 11"):
        ssim(v[:, :8], v[:, :8])


# --- depth: alignment, AbsRel, delta ----------------------------------------------


def _depth(seed=0, shape=(H, W)):
    return np.random.default_rng(seed).uniform(0.5, 4.0, size=shape)


@pytest.mark.parametrize("s", [0.7, 0.9, 1.1, 1.2, 1.3, 2.0])
def test_scaled_depth(s):
    truth = _depth()
    pred = s * truth
    none = depth_metrics(pred, truth)
    assert none["absrel"] == pytest.approx(abs(s - 1))
    assert none["delta1"] == (1.0 if max(s, 1 / s) < 1.25 else 0.0)
    assert none["delta2"] == (1.0 if max(s, 1 / s) < 1.25 ** 2 else 0.0)
    for mode in ("median", "lstsq"):
        m = depth_metrics(pred, truth, align=mode)
        assert m["absrel"] == pytest.approx(0.0, abs=1e-12)
        assert m["delta1"] == m["delta2"] == m["delta3"] == 1.0


def test_identical_depth():
    truth = _depth()
    assert depth_metrics(truth, truth) == {"absrel": 0.0, "delta1": 1.0, "delta2": 1.0, "delta3": 1.0}


def test_lstsq_recovers_a_scale_and_shift():
    truth = _depth(1)
    pred = (truth - 0.8) / 2.5  # truth = 2.5 pred + 0.8
    np.testing.assert_allclose(align_depth(pred, truth, None, "lstsq"), truth, atol=1e-12)
    # Median scaling cannot undo a shift.
    assert depth_metrics(pred, truth, align="median")["absrel"] > 0.05
    assert depth_metrics(pred, truth, align="lstsq")["absrel"] == pytest.approx(0.0, abs=1e-12)


def test_alignment_is_fitted_on_valid_pixels_only():
    truth = _depth(2)
    pred = 3.0 * truth
    valid = np.ones_like(truth, dtype=bool)
    valid[:, :5] = False
    pred[~valid] = 100.0  # outliers where the truth is not valid: must not pull the fit
    for mode in ("median", "lstsq"):
        a = align_depth(pred, truth, valid, mode)
        np.testing.assert_allclose(a[valid], truth[valid], atol=1e-12)
    assert align_depth(pred, truth, valid, "none") is not pred  # a float copy, same values
    np.testing.assert_array_equal(align_depth(pred, truth, valid, "none"), pred)


def test_constant_prediction_lstsq_is_the_mean():
    truth = _depth(3)
    a = align_depth(np.full_like(truth, 7.0), truth, None, "lstsq")
    np.testing.assert_allclose(a, truth.mean())


def _numpy_reference(pred, truth, valid):
    keep = valid & np.isfinite(truth) & (truth > 0)
    p, t = pred[keep], truth[keep]
    absrel = np.mean(np.abs(p - t) / t)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(p > 0, np.maximum(p / t, t / p), np.inf)
    return absrel, [np.mean(ratio < 1.25 ** k) for k in (1, 2, 3)]


def test_delta_and_absrel_match_numpy():
    rng = np.random.default_rng(7)
    truth = _depth(4, (40, 50))
    truth[rng.uniform(size=truth.shape) < 0.1] = 0.0     # holes
    truth[rng.uniform(size=truth.shape) < 0.05] = np.nan  # unknown
    pred = truth * rng.lognormal(sigma=0.3, size=truth.shape)
    pred = np.where(np.isnan(pred), 1.0, pred)
    pred[rng.uniform(size=truth.shape) < 0.05] = -0.5    # behind the camera: a miss, not a crash
    pred[0, 0] = 0.0
    valid = rng.uniform(size=truth.shape) < 0.9
    ref_absrel, ref_delta = _numpy_reference(pred, truth, valid)
    got = depth_metrics(pred, truth, valid)
    assert got["absrel"] == pytest.approx(ref_absrel, rel=1e-12)
    assert got["absrel"] == pytest.approx(abs_rel(pred, truth, valid), rel=1e-12)
    for k in (1, 2, 3):
        assert got[f"delta{k}"] == pytest.approx(ref_delta[k - 1], rel=1e-12)
        assert delta_accuracy(pred, truth, valid, 1.25 ** k) == got[f"delta{k}"]
    assert 0.3 < ref_delta[0] < ref_delta[1] < ref_delta[2] < 1.0


def test_depth_bad_input_names_the_argument():
    truth = _depth()
    with pytest.raises(ValueError, match=r"mode must be one of 'none', 'median', 'lstsq', got 'scale'"):
        align_depth(truth, truth, None, "scale")
    with pytest.raises(ValueError, match=r"align must be one of 'none', 'median', 'lstsq', got 'mean'"):
        depth_metrics(truth, truth, align="mean")
    with pytest.raises(ValueError, match=r"pred_depth must have the shape of truth_depth \(24, 32\), got \(24, 31\)"):
        depth_metrics(truth[:, :31], truth)
    with pytest.raises(ValueError, match=r"valid must have the shape of truth_depth"):
        depth_metrics(truth, truth, valid=np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="no pixel"):
        depth_metrics(truth, np.zeros_like(truth))
    with pytest.raises(ValueError, match="threshold must be > 1"):
        delta_accuracy(truth, truth, None, 0.8)
    with pytest.raises(ValueError, match="median of pred"):
        align_depth(-truth, truth, None, "median")
    assert DEPTH_ALIGN_MODES == ("none", "median", "lstsq")


# --- Chamfer: known answers and brute force ---------------------------------------


def test_chamfer_of_two_points_and_two_parallel_planes_is_the_distance():
    for d in (0.01, 0.5, 3.0):
        assert chamfer_l1(np.zeros((1, 3)), np.array([[d, 0.0, 0.0]])) == pytest.approx(d)
        # Identical grids on z = 0 and z = d: each point's nearest neighbour is straight across.
        g = np.stack(np.meshgrid(np.linspace(0, 1, 12), np.linspace(0, 1, 9), [0.0]), -1).reshape(-1, 3)
        assert chamfer_l1(g, g + [0.0, 0.0, d]) == pytest.approx(d)


def test_chamfer_matches_brute_force():
    rng = np.random.default_rng(8)
    for n, m in ((50, 80), (200, 31)):
        a, b = rng.normal(size=(n, 3)), rng.normal(size=(m, 3)) * 1.5 + 0.2
        d = np.linalg.norm(a[:, None] - b[None], axis=-1)
        assert chamfer_l1(a, b) == pytest.approx((d.min(1).mean() + d.min(0).mean()) / 2, rel=1e-12)


# --- score_rollout -------------------------------------------------------------------


def test_score_rollout_of_the_truth_is_perfect():
    xyz, m = _scene()
    rgb = _video()
    r = score_rollout(rgb, rgb, xyz, xyz, m, None, robot_mask=_robot_mask())
    assert set(r) == {"psnr", "ssim", "frames"} | GEOMETRY_KEYS
    assert r["psnr"] == PSNR_CAP_DB and r["ssim"] == pytest.approx(1.0)
    assert r["absrel"] == r["absrel_robot"] == r["chamfer_l1"] == r["chamfer_l1_robot"] == 0.0
    assert r["delta1"] == r["delta2"] == r["delta3"] == 1.0
    assert r["frames"] == T - 1
    assert score_rollout(rgb, rgb, xyz, xyz, m, None, skip_first=False)["frames"] == T


def test_score_rollout_key_names_are_the_tables():
    from harness.tables.metric_grid import METRICS

    xyz, m = _scene()
    r = score_rollout(_video(), _video(), xyz, xyz, m, None)
    table = {k for k in r if k in METRICS}
    assert table == {"psnr", "ssim", "absrel", "delta1", "delta2", "chamfer_l1"}
    assert {"psnr", "ssim", "fvd", "absrel", "delta", "chamfer_l1"} <= set(CONVENTIONS)


def test_missing_outputs_leave_their_keys_out():
    xyz, m = _scene()
    rgb = _video()
    rgb_only = score_rollout(_noisy(rgb, 5.0), rgb, None, None, None, None)
    assert set(rgb_only) == {"psnr", "ssim", "frames"}
    xyz_only = score_rollout(None, None, xyz * 1.1, xyz, m, None)
    assert set(xyz_only) == GEOMETRY_KEYS | {"frames"}
    # No robot mask: the robot keys are there but NaN (the prediction does have geometry).
    assert math.isnan(xyz_only["chamfer_l1_robot"]) and math.isnan(xyz_only["absrel_robot"])
    assert xyz_only["absrel"] == pytest.approx(0.1)
    # The robot never in view: NaN too.
    r = score_rollout(None, None, xyz, xyz, m, None, robot_mask=np.zeros((T, H, W), bool))
    assert math.isnan(r["chamfer_l1_robot"]) and math.isnan(r["absrel_robot"]) and r["chamfer_l1"] == 0.0


def test_score_rollout_agrees_with_rollout_metrics_and_aligns_depth():
    xyz, m = _scene()
    robot = _robot_mask()
    valid = np.random.default_rng(9).uniform(size=(T, H, W)) < 0.8
    pred = xyz * 1.15 + np.random.default_rng(10).normal(scale=0.01, size=xyz.shape)
    r = score_rollout(None, None, pred, xyz, m, valid, robot_mask=robot, n_points=300, seed=3)
    ref = rollout_metrics(pred, xyz, m, valid, n_points=300, seed=3)
    ref_robot = rollout_metrics(pred, xyz, m, valid, mask=robot, n_points=300, seed=3)
    assert r["chamfer_l1"] == pytest.approx(ref["chamfer_l1"], rel=1e-12)
    assert r["absrel"] == pytest.approx(ref["abs_rel"], rel=1e-12)
    assert r["chamfer_l1_robot"] == pytest.approx(ref_robot["chamfer_l1"], rel=1e-12)
    assert r["absrel_robot"] == pytest.approx(ref_robot["abs_rel"], rel=1e-12)
    assert r["frames"] == ref["frames"] == T - 1
    # Scale error mostly removed by alignment; Chamfer is of the pointmaps as given, so unchanged.
    for mode in ("median", "lstsq"):
        a = score_rollout(None, None, pred, xyz, m, valid, robot_mask=robot, align=mode, n_points=300, seed=3)
        assert a["absrel"] < 0.2 * r["absrel"] and a["delta1"] == 1.0
        assert a["chamfer_l1"] == r["chamfer_l1"]
    assert r["delta1"] == 1.0 and r["delta2"] == 1.0  # 1.15 < 1.25


def test_score_frames_is_what_score_rollout_averages():
    xyz, m = _scene()
    rgb = _video()
    pred_rgb = _noisy(rgb, 6.0)
    per = score_frames(pred_rgb, rgb, xyz * 1.05, xyz, m, None)
    assert [f["frame"] for f in per] == [1, 2, 3]
    mean, whole = summarise_scores(per), score_rollout(pred_rgb, rgb, xyz * 1.05, xyz, m, None)
    assert mean.keys() == whole.keys()
    for k in mean:  # NaN == NaN for the robot keys (no robot mask)
        assert mean[k] == whole[k] or (math.isnan(mean[k]) and math.isnan(whole[k])), k
    assert per[0]["psnr"] == pytest.approx(psnr(pred_rgb[1], rgb[1]))


def test_score_rollout_bad_input_names_the_argument():
    xyz, m = _scene()
    rgb = _video()
    with pytest.raises(ValueError, match="align must be one of"):
        score_rollout(rgb, rgb, xyz, xyz, m, None, align="affine")
    with pytest.raises(ValueError, match=r"pred_rgb must have the shape of truth_rgb"):
        score_rollout(rgb[:3], rgb, None, None, None, None)
    with pytest.raises(ValueError, match=r"pred_rgb must be uint8"):
        score_rollout(rgb / 255.0, rgb, None, None, None, None)
    with pytest.raises(ValueError, match=r"pred_rgb must have shape \(T, H, W, 3\)"):
        score_rollout(rgb[0], rgb[0], None, None, None, None)
    with pytest.raises(ValueError, match=r"truth_rgb is None"):
        score_rollout(rgb, None, None, None, None, None)
    with pytest.raises(ValueError, match=r"pred_xyz .*\(4, 24, 32, 3\).*\(3, 24, 32, 3\)"):
        score_rollout(None, None, xyz[:3], xyz, m, None)
    with pytest.raises(ValueError, match=r"pred_rgb has 3 frames but pred_xyz has 4"):
        score_rollout(rgb[:3], rgb[:3], xyz, xyz, m, None)
    with pytest.raises(ValueError, match=r"robot_mask must have shape"):
        score_rollout(None, None, xyz, xyz, m, None, robot_mask=np.zeros((T, H, 3), bool))
    bad = xyz.copy()
    bad[2, 3, 4] = np.nan
    with pytest.raises(ValueError, match=r"pred_xyz is non-finite"):
        score_rollout(None, None, bad, xyz, m, None)
    with pytest.raises(ValueError, match="both None"):
        score_rollout(None, rgb, None, xyz, m, None)


# --- FVD: Frechet distance ---------------------------------------------------------


def _whitened(n, d, seed):
    """n samples in R^d with sample mean exactly 0 and sample covariance (ddof=1) exactly I."""
    x = np.random.default_rng(seed).normal(size=(n, d))
    x -= x.mean(0)
    chol = np.linalg.cholesky(np.cov(x, rowvar=False, ddof=1))
    return x @ np.linalg.inv(chol).T


def test_frechet_of_identical_sets_is_zero():
    f = np.random.default_rng(11).normal(size=(64, 8))
    assert frechet_distance(f, f) == pytest.approx(0.0, abs=1e-8)


def test_frechet_isotropic_closed_form():
    d = 6
    mu1, mu2 = np.full(d, 0.5), np.linspace(-1, 1, d)
    s1, s2 = 0.7, 2.0
    a = mu1 + s1 * _whitened(200, d, 12)
    b = mu2 + s2 * _whitened(150, d, 13)
    expected = np.sum((mu1 - mu2) ** 2) + d * (s1 - s2) ** 2
    assert frechet_distance(a, b) == pytest.approx(expected, rel=1e-9)


def test_frechet_diagonal_and_general_covariances():
    d = 4
    std_a, std_b = np.array([1.0, 2.0, 0.5, 3.0]), np.array([2.0, 2.0, 1.0, 0.2])
    a = _whitened(300, d, 14) * std_a
    b = _whitened(300, d, 15) * std_b + 1.0
    expected = d * 1.0 + np.sum((std_a - std_b) ** 2)
    assert frechet_distance(a, b) == pytest.approx(expected, rel=1e-9)
    # Non-commuting covariances: tr sqrt(Ca Cb) = tr sqrt(Ca^1/2 Cb Ca^1/2), computed by eigh here.
    rng = np.random.default_rng(16)
    a = rng.normal(size=(100, 5)) @ rng.normal(size=(5, 5))
    b = rng.normal(size=(90, 5)) @ rng.normal(size=(5, 5)) + 0.3
    ca, cb = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    w, v = np.linalg.eigh(ca)
    half = v @ np.diag(np.sqrt(w)) @ v.T
    inner = np.linalg.eigvalsh(half @ cb @ half)
    mu = a.mean(0) - b.mean(0)
    expected = mu @ mu + np.trace(ca) + np.trace(cb) - 2 * np.sum(np.sqrt(np.clip(inner, 0, None)))
    assert frechet_distance(a, b) == pytest.approx(expected, rel=1e-8)


def test_frechet_bad_input():
    f = np.zeros((5, 3))
    with pytest.raises(ValueError, match=r"feats_a has 1 row"):
        frechet_distance(f[:1], f)
    with pytest.raises(ValueError, match=r"feats_b must have the feature size D of feats_a \(3\), got 2"):
        frechet_distance(f, f[:, :2])
    with pytest.raises(ValueError, match=r"feats_b must have shape \(N, D\)"):
        frechet_distance(f, f[0])


# --- FVD: the I3D path (a test stand-in network, NOT I3D) --------------------------

# The stand-in is scripted and saved with TorchScript, which torch deprecates (the I3D is TorchScript).
_no_jit_warnings = pytest.mark.filterwarnings("ignore:`torch.jit.:DeprecationWarning")


def _save_stand_in(tmp_path, keywords: bool):
    """A tiny TorchScript module with I3D's calling convention; a test stand-in, not the I3D."""
    import torch

    class StandInWithKeywords(torch.nn.Module):
        def forward(self, x, rescale: bool = True, resize: bool = True, return_features: bool = False):
            n = x.shape[0]
            flags = torch.tensor([float(rescale), float(resize), float(return_features)]).repeat(n, 1)
            dims = torch.tensor([float(x.shape[1]), float(x.shape[2]), float(x.shape[3]),
                                 float(x.shape[4])]).repeat(n, 1)
            return torch.cat([x.mean(dim=(2, 3, 4)), x.amin(dim=(2, 3, 4)), x.amax(dim=(2, 3, 4)), dims, flags], 1)

    class StandInPlain(torch.nn.Module):
        def forward(self, x):
            return x.mean(dim=(2, 3, 4))

    path = tmp_path / ("stand_in_keywords.pt" if keywords else "stand_in_plain.pt")
    torch.jit.save(torch.jit.script(StandInWithKeywords() if keywords else StandInPlain()), str(path))
    return path


@_no_jit_warnings
def test_i3d_path_explicit_env_and_missing(tmp_path, monkeypatch):
    monkeypatch.delenv(I3D_ENV, raising=False)
    assert i3d_path(None) is None
    assert fvd(_video()[None].repeat(2, 0), _video()[None].repeat(2, 0)) is None  # no I3D: FVD missing
    missing = tmp_path / "nowhere" / "i3d_torchscript.pt"
    with pytest.raises(ValueError, match=r"nowhere/i3d_torchscript.pt.*i3d_torchscript\.pt.*HARNESS_I3D"):
        i3d_path(str(missing))
    monkeypatch.setenv(I3D_ENV, str(missing))
    with pytest.raises(ValueError, match=r"HARNESS_I3D, '.*nowhere/i3d_torchscript.pt', is not a file"):
        i3d_path(None)
    real = _save_stand_in(tmp_path, keywords=False)
    monkeypatch.setenv(I3D_ENV, str(real))
    assert i3d_path(None) == real
    other = _save_stand_in(tmp_path, keywords=True)
    assert i3d_path(str(other)) == other  # an explicit path wins over the environment


@_no_jit_warnings
def test_i3d_features_preprocessing(tmp_path):
    model = load_i3d(_save_stand_in(tmp_path, keywords=True))
    v = np.zeros((3, 5, 20, 30, 3), np.uint8)
    v[..., 1] = 255
    v[..., 2] = 51
    v[1, :, :, :, 0] = 255
    f = i3d_features(model, v, batch_size=2)
    assert f.shape == (3, 16) and f.dtype == np.float64
    mean, lo, hi, dims, flags = f[:, :3], f[:, 3:6], f[:, 6:9], f[:, 9:13], f[:, 13:]
    # Constant channels stay constant through the bilinear resize; scaled to [-1, 1], channel order RGB.
    np.testing.assert_allclose(mean[0], [-1.0, 1.0, 51 / 127.5 - 1], atol=1e-6)
    np.testing.assert_allclose(mean[1], [1.0, 1.0, 51 / 127.5 - 1], atol=1e-6)
    np.testing.assert_allclose(lo, mean, atol=1e-6)
    np.testing.assert_allclose(hi, mean, atol=1e-6)
    np.testing.assert_array_equal(dims, [[3, 5, 224, 224]] * 3)  # (N, 3, T, 224, 224)
    np.testing.assert_array_equal(flags, [[0, 0, 1]] * 3)       # rescale=False, resize=False, features


@_no_jit_warnings
def test_i3d_features_falls_back_to_a_plain_call_and_fvd_runs(tmp_path, monkeypatch):
    path = _save_stand_in(tmp_path, keywords=False)
    model = load_i3d(path)
    rng = np.random.default_rng(17)
    a = rng.integers(0, 256, size=(6, 3, 16, 16, 3), dtype=np.uint8)
    f = i3d_features(model, a)
    assert f.shape == (6, 3)
    np.testing.assert_allclose(f, a.reshape(6, -1, 3).mean(1) / 127.5 - 1, atol=1e-5)
    monkeypatch.setenv(I3D_ENV, str(path))
    assert fvd(a, a) == pytest.approx(0.0, abs=1e-8)
    b = np.clip(a.astype(int) + 40, 0, 255).astype(np.uint8)
    assert fvd(a, b, str(path)) > 0.01
    with pytest.raises(ValueError, match=r"videos must have shape \(N, T, H, W, 3\)"):
        i3d_features(model, a[0])
    with pytest.raises(ValueError, match=r"videos must be uint8"):
        i3d_features(model, a.astype(np.float32))
