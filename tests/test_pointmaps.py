import numpy as np

from harness.core.api import CameraSpec
from harness.core.geometry import depth_to_xyz, gl_to_cv, project


def look_down_camera(height=1.0):
    k = np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]])
    cam2world = np.eye(4)
    cam2world[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down, OpenCV axes
    cam2world[2, 3] = height
    return CameraSpec(k, cam2world)


def test_flat_floor_backprojects_to_its_plane():
    cam = look_down_camera(1.0)
    xyz = depth_to_xyz(np.ones((48, 64), np.float32), cam)
    assert np.allclose(xyz[..., 2], 0.0, atol=1e-6)
    # the principal point looks straight down at the origin
    assert np.allclose(xyz[24, 32, :2], [0.5 / 50, -0.5 / 50], atol=1e-6)


def test_project_inverts_backprojection():
    cam = look_down_camera(2.0)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, (48, 64)).astype(np.float32)
    xyz = depth_to_xyz(depth, cam)
    uv, z = project(xyz.reshape(-1, 3), cam)
    v, u = np.mgrid[0:48, 0:64]
    assert np.allclose(uv[:, 0], u.ravel() + 0.5, atol=1e-3) and np.allclose(uv[:, 1], v.ravel() + 0.5, atol=1e-3)
    assert np.allclose(z, depth.ravel(), atol=1e-5)


def test_missing_depth_is_nan_not_a_point():
    cam = look_down_camera()
    d = np.ones((48, 64), np.float32)
    d[0, 0] = 0
    d[1, 1] = np.inf
    xyz = depth_to_xyz(d, cam)
    assert np.isnan(xyz[0, 0]).all() and np.isnan(xyz[1, 1]).all() and np.isfinite(xyz[2, 2]).all()


def test_gl_to_cv_flips_y_and_z():
    m = gl_to_cv(np.eye(4))
    assert np.allclose(m[:3, :3], np.diag([1, -1, -1]))
