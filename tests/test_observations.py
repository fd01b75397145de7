"""The observation pipeline on real simulator frames: pointmaps against known world points, the
robot mask against the simulator's geometry and against masks checked by hand (tests/data/)."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from harness.core.geometry import project

DATA = Path(__file__).parent / "data"
SEEDS = [100000, 100001, 100002, 100003, 100004]


def pixel_of(point, camera):
    uv, z = project(np.asarray(point)[None], camera)
    return int(np.floor(uv[0, 1])), int(np.floor(uv[0, 0])), float(z[0])


def maniskill_truth(task):
    u = task.env.unwrapped
    cube_p = u.cube.pose.p[0].cpu().numpy()
    half = float(np.asarray(u.cube_half_size).reshape(-1)[0])
    links = np.stack([link.pose.p[0].cpu().numpy() for link in u.agent.robot.links])
    # Panda links are under 0.2 m from their frame origin: a bounding sphere of 0.2 m per link.
    return cube_p, np.array([half, half, half]), (links, np.full(len(links), 0.2)), 0.0  # table at z = 0


def robosuite_truth(task):
    env = task.env
    sim = env.sim
    cube_p = np.array(sim.data.body_xpos[env.cube_body_id])
    half = np.array(env.cube.size)
    # Bounding spheres of every robot geom (arm, gripper, mount), from MuJoCo's own geom_rbound.
    ids = task._robot_geoms
    spheres = (np.array(sim.data.geom_xpos[ids]), np.array(sim.model.geom_rbound[ids]) + 0.01)
    return cube_p, half, spheres, float(env.model.mujoco_arena.table_offset[2])


CASES = [("pickcube_render", maniskill_truth), ("lift_render", robosuite_truth)]


@pytest.mark.parametrize("fixture,truth", CASES)
def test_xyz_of_cube_top_matches_world_position(request, fixture, truth):
    task = request.getfixturevalue(fixture)
    checked = 0
    for seed in SEEDS:
        obs = task.reset(seed)
        cube_p, half, _, _ = truth(task)
        top = cube_p + np.array([0.0, 0.0, half[2]])
        r, c, z = pixel_of(top, obs.camera)
        h, w = obs.depth.shape
        assert 0 <= r < h and 0 <= c < w and z > 0, "the cube should be in view"
        if obs.robot_mask[r, c]:
            continue  # occluded by the arm on this seed
        err = np.linalg.norm(obs.xyz[r, c] - top)
        # The pixel centre and the projected point differ by under half a pixel on the top face.
        assert err < 0.01, f"seed {seed}: XYZ at the cube's top centre is {err * 100:.2f} cm off"
        checked += 1
    assert checked >= 3


def test_pickcube_goal_is_in_the_image(pickcube_render):
    """The instruction names the green goal and no observation carries its position, so the camera
    must show it (ManiSkill hides it from sensors; the adapter shows it): where the arm does not
    cover it, the pixel at the goal's centre sees the goal sphere, not the table behind it."""
    task = pickcube_render
    radius = float(task.env.unwrapped.goal_thresh)
    seen = 0
    for seed in SEEDS:
        obs = task.reset(seed)
        goal = task.privileged()["goal_site_pose"][:3]
        r, c, z = pixel_of(goal, obs.camera)
        h, w = obs.depth.shape
        assert 0 <= r < h and 0 <= c < w and z > 0, f"seed {seed}: the goal should be in view"
        if obs.robot_mask[r, c]:
            continue  # the arm is in front of it
        err = np.linalg.norm(obs.xyz[r, c] - goal)
        assert err < radius + 0.01, f"seed {seed}: the goal's pixel sees a point {err:.3f} m from its centre"
        g = obs.rgb[r, c].astype(int)
        assert g[1] > g[0] + 40 and g[1] > g[2] + 40, f"seed {seed}: the goal's pixel is {g.tolist()}, not green"
        seen += 1
    assert seen >= 3


@pytest.mark.parametrize("fixture,truth", CASES)
def test_table_pixels_lie_on_table_plane(request, fixture, truth):
    task = request.getfixturevalue(fixture)
    obs = task.reset(SEEDS[0])
    cube_p, half, _, table_z = truth(task)
    xyz = obs.xyz.reshape(-1, 3)
    ok = np.isfinite(xyz).all(1) & ~obs.robot_mask.reshape(-1)
    near_cube = np.abs(xyz[:, :2] - cube_p[:2]).max(1) < 0.15  # a patch of table around the cube
    above_table = np.abs(xyz[:, 2] - table_z) < 0.05
    pts = xyz[ok & near_cube & above_table & (np.abs(xyz[:, :2] - cube_p[:2]).max(1) > 0.04)]
    assert len(pts) > 20
    assert np.percentile(np.abs(pts[:, 2] - table_z), 95) < 0.01


@pytest.mark.parametrize("fixture,truth", CASES)
def test_robot_mask_is_the_robot_and_nothing_else(request, fixture, truth):
    task = request.getfixturevalue(fixture)
    obs = task.reset(SEEDS[0])
    cube_p, half, (centres, radii), table_z = truth(task)
    mask = obs.robot_mask
    assert 0.01 < mask.mean() < 0.5
    xyz = obs.xyz
    in_cube = (np.abs(xyz - cube_p) <= half + 0.002).all(-1)
    assert in_cube.sum() > 0 and not (mask & in_cube).any(), "cube pixels must not be in the robot mask"
    # Every masked pixel lies on the robot's body: inside the bounding sphere of one of its parts.
    d = np.linalg.norm(xyz[mask][:, None, :] - centres[None], axis=-1)
    assert np.mean((d < radii[None]).any(1)) > 0.99


@pytest.mark.parametrize("fixture,name", [("pickcube_render", "PickCube"), ("lift_render", "Lift")])
def test_robot_mask_matches_the_frame_checked_by_hand(request, fixture, name):
    """tests/data holds masks that were inspected as overlays on their RGB frames."""
    task = request.getfixturevalue(fixture)
    obs = task.reset(SEEDS[0])
    ref = cv2.imread(str(DATA / f"{name}_robot_mask_seed{SEEDS[0]}.png"), cv2.IMREAD_GRAYSCALE) > 127
    iou = (ref & obs.robot_mask).sum() / (ref | obs.robot_mask).sum()
    assert iou > 0.97, f"robot mask IoU with the hand-checked frame is {iou:.3f}"


@pytest.mark.parametrize("fixture", ["pickcube_render", "lift_render"])
def test_same_seed_same_initial_state_whatever_ran_before(request, fixture):
    task = request.getfixturevalue(fixture)
    a = task.reset(SEEDS[1])
    rng = np.random.default_rng(0)
    for _ in range(5):
        task.step(rng.uniform(task.spec.action_low, task.spec.action_high))
    task.reset(SEEDS[2])
    b = task.reset(SEEDS[1])
    assert np.array_equal(a.proprio, b.proprio)
    assert all(np.array_equal(a.privileged[k], b.privileged[k]) for k in a.privileged if k != "tcp_pose")
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    c = task.reset(SEEDS[3])
    assert not np.array_equal(a.privileged[next(iter(k for k in a.privileged if "cube" in k))],
                              c.privileged[next(iter(k for k in c.privileged if "cube" in k))])


def test_observation_fields_and_dtypes(pickcube_render, lift_render):
    for task in (pickcube_render, lift_render):
        obs = task.reset(SEEDS[0])
        h, w = task.spec.image_size
        assert obs.rgb.shape == (h, w, 3) and obs.rgb.dtype == np.uint8
        assert obs.depth.shape == (h, w) and obs.depth.dtype == np.float32
        assert obs.xyz.shape == (h, w, 3) and obs.robot_mask.dtype == bool
        assert obs.proprio.shape == (task.spec.proprio_dim,)
        assert obs.instruction == task.instruction


@pytest.mark.parametrize("fixture", ["pickcube_render", "lift_render"])
def test_unobserved_steps_change_nothing_but_the_cameras(fixture, request):
    """step(observe=False) skips the cameras; every observed step equals what the simulator's own
    step (cameras on throughout) returns, images, masks and state alike."""
    task = request.getfixturevalue(fixture)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(task.spec.action_low, task.spec.action_high) * 0.3 for _ in range(10)]

    def raw_step(a):  # the simulator's step as it comes, cameras rendering every step
        out = task.env.step(task.check_action(a))
        return task._observation(out[0])

    task.reset(7)
    every = [raw_step(a) for a in actions]
    task.reset(7)
    sparse = [task.step(a, observe=(i % 4 == 3)).obs for i, a in enumerate(actions)]
    for i, (full, obs) in enumerate(zip(every, sparse)):
        # State on every step: an ee_pose converter reads it between the observed steps.
        np.testing.assert_array_equal(obs.proprio, full.proprio, err_msg=f"step {i}: proprio")
        for key, value in full.privileged.items():
            np.testing.assert_array_equal(obs.privileged[key], value, err_msg=f"step {i}: {key}")
        if i % 4 != 3:
            assert obs.rgb is None and obs.xyz is None
            continue
        for field in ("rgb", "depth", "xyz", "robot_mask"):
            np.testing.assert_array_equal(getattr(obs, field), getattr(full, field), err_msg=f"step {i}: {field}")
    task.reset(7)  # leave the shared task with its cameras on
    assert task.step(actions[0]).obs.rgb is not None
