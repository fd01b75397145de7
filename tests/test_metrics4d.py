import numpy as np
import pytest

from harness.metrics4d import (
    FrameMetrics,
    abs_rel,
    chamfer_l1,
    depth_from_xyz,
    frame_metrics,
    persistence_baseline,
    rollout_metrics,
)

H, W, F = 24, 32, 30.0
K = np.array([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])


def _world2cam():
    """A camera that is neither at the origin nor axis-aligned, so frames matter."""
    a = 0.3
    r = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = [0.2, -0.1, 0.5]
    return m


def _unproject(depth, world2cam):
    """Pinhole unprojection of a depth map to a world pointmap (OpenCV axes)."""
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]].astype(np.float64)
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    cam = (pix @ np.linalg.inv(K).T) * depth[..., None]
    cam2world = np.linalg.inv(world2cam)
    return cam @ cam2world[:3, :3].T + cam2world[:3, 3]


def _scene(T=5, step=3):
    """A plane at depth 2 with an 8x8 px box at depth 1.5 moving right by `step` px per frame."""
    m = _world2cam()
    depth = np.full((T, H, W), 2.0)
    box = np.zeros((T, H, W), dtype=bool)
    for t in range(T):
        box[t, 8:16, 2 + step * t:10 + step * t] = True
    depth[box] = 1.5
    xyz = np.stack([_unproject(depth[t], m) for t in range(T)])
    return xyz, depth, box, m


# --- chamfer_l1 -------------------------------------------------------------------


def test_chamfer_self_is_zero():
    pts = np.random.default_rng(0).normal(size=(50, 3))
    assert chamfer_l1(pts, pts) == 0.0


def test_chamfer_translation_of_separated_points():
    # Points 10 apart, shifted by 1 along x: every nearest neighbour is its own copy.
    a = np.array([[0.0, 0, 0], [10.0, 0, 0], [0.0, 10, 0]])
    for d in (1.0, -0.5):
        assert chamfer_l1(a, a + [d, 0, 0]) == pytest.approx(abs(d))


def test_chamfer_convention_means_halved():
    # pred->truth: 0; truth->pred: mean(0, 3) = 1.5; halved sum -> 0.75.
    pred = np.array([[0.0, 0, 0]])
    truth = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    assert chamfer_l1(pred, truth) == pytest.approx(0.75)
    # Euclidean, not squared, not per-axis L1: (3,4,0) is 5 away.
    assert chamfer_l1(np.zeros((1, 3)), np.array([[3.0, 4, 0]])) == pytest.approx(5.0)


def test_chamfer_symmetric():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(40, 3)), rng.normal(size=(25, 3)) + 0.3
    assert chamfer_l1(a, b) == pytest.approx(chamfer_l1(b, a))


def test_chamfer_empty_and_bad_shape():
    with pytest.raises(ValueError, match="pred is empty"):
        chamfer_l1(np.zeros((0, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="truth is empty"):
        chamfer_l1(np.zeros((2, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r"truth must have shape \(N, 3\), got \(4, 2\)"):
        chamfer_l1(np.zeros((2, 3)), np.zeros((4, 2)))


# --- abs_rel / depth_from_xyz -----------------------------------------------------


def test_abs_rel_hand_example():
    pred = np.array([[1.0, 2.0], [3.0, 4.0]])
    truth = np.array([[2.0, 2.0], [0.0, 5.0]])
    # |1-2|/2 = 0.5, 0, (t == 0 skipped), |4-5|/5 = 0.2 -> 0.7 / 3
    assert abs_rel(pred, truth) == pytest.approx(0.7 / 3)
    valid = np.array([[True, True], [True, False]])
    assert abs_rel(pred, truth, valid) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="no pixel"):
        abs_rel(pred, np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"pred_depth.*\(2, 2\).*\(3, 2\)"):
        abs_rel(np.zeros((3, 2)), truth)


def test_depth_from_xyz_inverts_unprojection():
    m = _world2cam()
    depth = np.random.default_rng(2).uniform(0.5, 3.0, size=(H, W))
    xyz = _unproject(depth, m)
    np.testing.assert_allclose(depth_from_xyz(xyz, m), depth, atol=1e-12)
    with pytest.raises(ValueError, match=r"world2cam must have shape \(4, 4\), got \(3, 4\)"):
        depth_from_xyz(xyz, m[:3])
    with pytest.raises(ValueError, match=r"xyz must have shape \(H, W, 3\)"):
        depth_from_xyz(xyz[0], m)


# --- rollout_metrics --------------------------------------------------------------


def test_perfect_prediction_scores_zero():
    xyz, _, _, m = _scene()
    r = rollout_metrics(xyz, xyz, m, None)
    assert r == {"chamfer_l1": 0.0, "abs_rel": 0.0, "frames": 4}
    assert rollout_metrics(xyz, xyz, m, None, skip_first=False)["frames"] == 5


def test_persistence_worse_than_truth_and_small_noise():
    xyz, _, _, m = _scene()
    persist = persistence_baseline(xyz)
    assert persist.shape == xyz.shape
    np.testing.assert_array_equal(persist[3], xyz[0])
    noisy = xyz + np.random.default_rng(3).normal(scale=1e-3, size=xyz.shape)

    r_truth = rollout_metrics(xyz, xyz, m, None)
    r_noisy = rollout_metrics(noisy, xyz, m, None)
    r_persist = rollout_metrics(persist, xyz, m, None)
    assert r_truth["chamfer_l1"] < r_noisy["chamfer_l1"] < r_persist["chamfer_l1"]
    assert r_truth["abs_rel"] < r_noisy["abs_rel"] < r_persist["abs_rel"]
    assert r_persist["chamfer_l1"] > 5 * r_noisy["chamfer_l1"]
    # Frame 0 is the conditioning frame: persistence is perfect there.
    per = frame_metrics(persist, xyz, m, None, skip_first=False)
    assert isinstance(per[0], FrameMetrics) and per[0].frame == 0
    assert per[0].chamfer_l1 == 0.0 and per[0].abs_rel == 0.0


def test_masked_evaluation_uses_only_masked_pixels():
    xyz, _, box, m = _scene()
    pred = xyz.copy()
    truth = xyz.copy()
    # Garbage outside the mask in both: must not reach the score.
    pred[~box] += 100.0
    truth[~box] = np.nan
    r = rollout_metrics(pred, truth, m, None, mask=box)
    assert r == {"chamfer_l1": 0.0, "abs_rel": 0.0, "frames": 4}

    # An error on the masked region shows, and equals the chamfer of the masked sets.
    pred = xyz.copy()
    pred[box] += [0.01, 0.0, 0.0]
    r = rollout_metrics(pred, xyz, m, None, mask=box, skip_first=False)
    expected = np.mean([chamfer_l1(pred[t][box[t]], xyz[t][box[t]]) for t in range(5)])
    assert r["chamfer_l1"] == pytest.approx(expected) and r["chamfer_l1"] > 0
    assert r["frames"] == 5

    # Frames where the mask is empty are not scored.
    mask = box.copy()
    mask[2] = False
    assert rollout_metrics(xyz, xyz, m, None, mask=mask)["frames"] == 3


def test_truth_valid_excludes_pixels():
    xyz, _, box, m = _scene()
    pred = xyz.copy()
    pred[box] += 5.0
    # Everything wrong is invalid in the truth, so nothing wrong is scored.
    assert rollout_metrics(pred, xyz, m, ~box)["chamfer_l1"] == 0.0


def test_subsampling_is_deterministic():
    xyz, _, _, m = _scene()
    noisy = xyz + np.random.default_rng(4).normal(scale=1e-2, size=xyz.shape)
    a = frame_metrics(noisy, xyz, m, None, n_points=100, seed=7)
    b = frame_metrics(noisy, xyz, m, None, n_points=100, seed=7)
    c = frame_metrics(noisy, xyz, m, None, n_points=100, seed=8)
    assert a == b and a != c
    assert all(f.n_points == 100 and f.n_pixels == H * W for f in a)
    # A frame's sample does not depend on whether frame 0 was scored.
    d = frame_metrics(noisy, xyz, m, None, n_points=100, seed=7, skip_first=False)
    assert d[1:] == a


def test_shape_mismatch_names_argument():
    xyz, _, box, m = _scene()
    with pytest.raises(ValueError, match=r"pred_xyz .*\(5, 24, 32, 3\).*\(4, 24, 32, 3\)"):
        rollout_metrics(xyz[:4], xyz, m, None)
    with pytest.raises(ValueError, match=r"truth_xyz must have shape \(T, H, W, 3\)"):
        rollout_metrics(xyz, xyz[..., :2], m, None)
    with pytest.raises(ValueError, match=r"truth_valid .*\(5, 24, 32\).*\(5, 24, 31\)"):
        rollout_metrics(xyz, xyz, m, box[..., :31])
    with pytest.raises(ValueError, match=r"mask .*\(5, 24, 32\).*\(4, 24, 32\)"):
        rollout_metrics(xyz, xyz, m, None, mask=box[:4])
    with pytest.raises(ValueError, match="world2cam"):
        rollout_metrics(xyz, xyz, np.eye(3), None)
    with pytest.raises(ValueError, match=r"truth_xyz must have shape \(T, H, W, 3\)"):
        persistence_baseline(xyz[0])
