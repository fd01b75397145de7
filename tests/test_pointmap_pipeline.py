import numpy as np

from harness.core.api import CameraSpec
from harness.core.geometry import fit_4dnex
from tasks.pointmap_pipeline import camera_problems, filter_clips, to_first_camera


def cam(height=1.0, f=50.0, x=0.0):
    m = np.eye(4)
    m[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down
    m[:3, 3] = [x, 0.0, height]
    return CameraSpec(np.array([[f, 0, 32], [0, f, 24], [0, 0, 1.0]]), m)


def test_xyz_is_expressed_in_the_first_camera_frame():
    depth = np.ones((2, 48, 64), np.float32)
    xyz = to_first_camera(depth, [cam(1.0), cam(1.0, x=0.5)])
    # frame 0: the floor 1 m along the optical axis; frame 1's camera moved 0.5 m along world x
    assert np.allclose(xyz[0, ..., 2], 1.0, atol=1e-5)
    # pixel (32, 24) of frame 1 sees world (0.51, -0.01, 0), which camera 0 sees at (0.51, 0.01, 1)
    assert np.allclose(xyz[1, 24, 32], [0.51, 0.01, 1.0], atol=1e-4)


def test_4dnex_normalisation_maps_to_unit_cube_isotropically():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(4, 16, 16, 3)) * np.array([1.0, 2.0, 0.5]) + np.array([3.0, -1.0, 5.0])
    pts[0, 0, 0] = [1e6, 1e6, 1e6]  # an outlier the percentile clip must ignore
    norm = fit_4dnex(pts)
    out = norm.apply(pts)
    assert out.min() >= -1 - 1e-6 and out.max() <= 1 + 1e-6
    half = (norm.high - norm.low) / 2 / norm.scale
    assert np.isclose(half.max(), 1.0) and half.min() < 0.5  # one scale for all axes
    inside = (pts > norm.low).all(-1) & (pts < norm.high).all(-1)
    assert np.allclose(norm.invert(out)[inside], pts[inside], atol=1e-4)


def test_corrupt_cameras_are_named_and_counted():
    good = cam()
    nan = CameraSpec(good.intrinsics, np.full((4, 4), np.nan))
    neg = CameraSpec(np.array([[-5.0, 0, 1], [0, 5, 1], [0, 0, 1]]), good.cam2world)
    skew = CameraSpec(good.intrinsics, np.diag([1.2, 1.0, 1.0, 1.0]))
    assert camera_problems(good) == []
    assert camera_problems(nan) == ["non-finite camera parameters"]
    assert camera_problems(neg) == ["non-positive focal length"]
    assert camera_problems(skew) == ["rotation is not orthonormal"]
    keep, report = filter_clips([[good, good], [good, nan], [neg], [skew, good], [good]])
    assert keep == [0, 4] and report.kept == 2 and sum(report.rejected.values()) == 3
    assert "non-finite camera parameters" in str(report) and "kept 2 clips" in str(report)
