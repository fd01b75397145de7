"""PointAction as a harness method: configs, action space, world model checkpoints, training units in
the runner (trained once, resumed without retraining), and an end-to-end oracle-4d episode."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from harness.core.errors import ConfigError, IncompatibleError
from harness.runner import RunOptions, plan, run
from methods.pointaction import action_space
from methods.pointaction.method import VARIANTS, PointActionConfig
from tasks.chunks import chunk_indices


def _reloaded_generation(wm, tmp_path, rgb0, xyz0, instruction: str, cam) -> np.ndarray:
    """Save `wm`, load it back and generate 9 frames of XYZ from seed 0 (to compare bit for bit)."""
    from methods.pointaction.world_model import PointWorldModel

    wm.save(tmp_path / "wm")
    return PointWorldModel.load(tmp_path / "wm").generate(rgb0, xyz0, instruction, 9, seed=0, camera=cam)[1]


def test_config_names_bad_values():
    with pytest.raises(ValueError, match="did you mean 'xyz-robot'"):
        PointActionConfig(variant="xyz-robo")
    with pytest.raises(ValueError, match="replan_every"):
        PointActionConfig(replan_every=-1)
    assert set(VARIANTS) == {"rgb", "rgb+xyz-robot", "xyz-scene", "xyz-robot+scene", "xyz-robot-da3", "xyz-robot",
                             "oracle-4d"}


def test_action_space_round_trip_is_continuous_near_a_half_turn():
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_euler("xyz", [[np.pi - 1e-3, 0, 0.1], [-np.pi + 1e-3, 0, 0.1]]).as_rotvec()
    ee = np.concatenate([[[0.1, 0.2, 0.3], [0.1, 0.2, 0.3]], rv, [[1.0], [-1.0]]], -1).astype(np.float32)
    six = action_space.to_decoder(ee)
    # two nearly equal orientations whose axis-angle vectors are far apart are close in 6D
    assert np.abs(rv[0] - rv[1]).max() > 1 and np.abs(six[0, 3:9] - six[1, 3:9]).max() < 0.01
    back = action_space.from_decoder(six)
    r0, r1 = Rotation.from_rotvec(back[:, 3:6]), Rotation.from_rotvec(ee[:, 3:6])
    assert (r0.inv() * r1).magnitude().max() < 1e-4 and np.allclose(back[:, :3], ee[:, :3])
    assert list(back[:, 6]) == [1.0, -1.0]


def test_chunk_time_base_pads_with_the_last_step():
    fi, ai = chunk_indices(10, frames=8, stride=2)
    assert list(fi) == [0, 2, 4, 6, 8, 9, 9, 9] and list(ai) == [1, 3, 5, 7, 9, 9, 9, 9]
    fi, _ = chunk_indices(100, frames=3, stride=2, start=10)
    assert list(fi) == [10, 12, 14]


def test_world_model_trains_saves_and_loads_bit_exact(tmp_path):
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (3, 9, 32, 32, 3)).astype(np.uint8)
    xyz = rng.normal(size=(3, 9, 32, 32, 3)).astype(np.float32)
    xyz[0, 0, 0, 0] = np.nan  # a pixel without a depth return
    torch.manual_seed(0)
    wm = PointWorldModel(WorldModelConfig(codec_steps=3, rgb_steps=3, joint_steps=3, spatial_factor=8))
    out = wm.fit(rgb, xyz, ["lift the cube"] * 3)
    assert np.isfinite(out["joint_loss"]).all() and wm.lora
    lora = [n for n, p in wm.dit.named_parameters() if p.requires_grad]
    assert lora and all("lora" in n or "modality" in n for n in lora)
    r1, x1 = wm.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=3)
    assert r1.shape == (9, 32, 32, 3) and r1.dtype == np.uint8 and x1.shape == (9, 32, 32, 3)
    wm.save(tmp_path / "wm")
    again = PointWorldModel.load(tmp_path / "wm")
    r2, x2 = again.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=3)
    assert np.array_equal(r1, r2) and np.array_equal(x1, x2)
    assert not list(tmp_path.glob("**/*.pt")) and not list(tmp_path.glob("**/*.pkl"))
    # The rollout keeps the given first frame exactly (the codec codes later frames as changes from it).
    assert np.array_equal(r1[0], rgb[0, 0])
    ok = ~np.isnan(xyz[0, 0])
    assert np.array_equal(x1[0][ok], xyz[0, 0][ok]) and np.isfinite(x1).all()


def test_world_model_training_does_not_depend_on_what_the_process_drew_before(tmp_path):
    """A worker may have trained or run anything before it builds a world model: the same seed gives
    the same checkpoint."""
    from methods.pointaction.method import _train_world
    from methods.pointaction.world_model import WorldModelConfig

    rng = np.random.default_rng(0)
    c2w = np.eye(4)
    clips = [{"rgb": rng.integers(0, 255, (9, 32, 32, 3)).astype(np.uint8),
              "xyz": rng.normal(size=(9, 32, 32, 3)).astype(np.float32), "cam2world": c2w} for _ in range(2)]
    spec = WorldModelConfig(codec_steps=2, rgb_steps=2, joint_steps=2, spatial_factor=8)
    for name, state in (("a", 1), ("b", 2)):
        torch.manual_seed(state)  # another history of global draws
        torch.rand(state * 7)
        _train_world(clips, "lift the cube", spec, 5, tmp_path / name, lambda m: None)
    for f in sorted(p.name for p in (tmp_path / "a").glob("*.safetensors")):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_first_frame_referencing_round_trips_and_zeroes_what_does_not_move():
    from methods.pointaction.world_geometry import compand, expand, fit_motion_scale, referenced, unreferenced

    v = torch.rand(2, 3, 9, 8, 8) * 2 - 1
    v[:, :, 5:] = v[:, :, :1]  # frames 5.. equal the first: nothing moved
    r = referenced(v)
    assert torch.equal(r[:, :, 0], v[:, :, 0]) and r[:, :, 5:].abs().max() == 0
    assert r.abs().max() <= 1  # halved changes still fit the codec's [-1, 1]
    assert torch.allclose(unreferenced(r, v[:, :, :1]), v, atol=1e-6)
    xyz = np.zeros((2, 5, 4, 4, 3), np.float32)
    xyz[:, 1:, 0, 0, 0] = np.linspace(0.05, 0.2, 4)  # one pixel moves up to 20 cm, the rest stay put
    assert fit_motion_scale(xyz, pct=100) == pytest.approx(0.2)  # the still pixels do not shrink it
    d = np.array([0.0, 1e-3, -0.05, 0.3, -9.0, 20.0], np.float32)
    y = compand(d, 10.0)
    assert y[0] == 0 and np.abs(y).max() <= 1 and np.all(np.diff(np.abs(y[:5])) > 0)
    assert np.allclose(expand(y, 10.0)[:5], d[:5], rtol=1e-4, atol=1e-6) and expand(y, 10.0)[5] == pytest.approx(10)
    assert np.abs(expand(np.float32(0.01), 10.0)) < 1e-4  # a codec error of 0.01 at rest: < 0.1 mm


def test_generated_points_onto_viewing_rays_only_remove_error():
    from harness.core.api import CameraSpec
    from methods.pointaction.world_geometry import camera_rays, onto_rays
    from harness.core.geometry import depth_to_xyz

    rng = np.random.default_rng(0)
    c2w = np.eye(4)
    c2w[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float64)  # looking along +y
    c2w[:3, 3] = [0.2, -1.0, 0.8]
    cam = CameraSpec(np.array([[40.0, 0, 16], [0, 40.0, 12], [0, 0, 1]]), c2w)
    truth = depth_to_xyz(rng.uniform(0.5, 5.0, (24, 32)).astype(np.float32), cam)
    origin, rays = camera_rays(cam, (24, 32))
    assert np.allclose(onto_rays(truth, origin, rays), truth, atol=1e-5)  # what a pixel sees is on its ray
    noisy = truth + rng.normal(0, 0.1, truth.shape)
    fixed = onto_rays(noisy, origin, rays)
    before, after = np.linalg.norm(noisy - truth, axis=-1), np.linalg.norm(fixed - truth, axis=-1)
    assert np.all(after <= before + 1e-6) and after.mean() < 0.7 * before.mean()


def test_world_model_with_a_reference_codec_generates_onto_the_cameras_rays(tmp_path):
    from harness.core.api import CameraSpec
    from methods.pointaction.world_geometry import camera_rays
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig
    from harness.core.geometry import depth_to_xyz

    rng = np.random.default_rng(1)
    cam = CameraSpec(np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]]), np.eye(4))
    xyz = np.stack([[depth_to_xyz(rng.uniform(1, 3, (32, 32)).astype(np.float32), cam) for _ in range(9)]
                    for _ in range(2)]).astype(np.float32)
    rgb = rng.integers(0, 255, (2, 9, 32, 32, 3)).astype(np.uint8)
    torch.manual_seed(0)
    wm = PointWorldModel(WorldModelConfig(codec_steps=3, rgb_steps=2, joint_steps=2, spatial_factor=8,
                                                 codec_reference=True))
    wm.fit(rgb, xyz, ["lift the cube"] * 2)
    _, x = wm.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=0, camera=cam)
    origin, rays = camera_rays(cam, (32, 32))
    off = np.cross(x[1:] - origin, rays)  # distance from each pixel's ray
    assert np.abs(off).max() < 1e-4 and np.array_equal(x[0], xyz[0, 0])
    again = _reloaded_generation(wm, tmp_path, rgb[0, 0], xyz[0, 0], "lift the cube", cam)
    assert np.array_equal(x, again)


def test_ray_depth_world_model_keeps_still_pixels_and_generates_on_the_rays(tmp_path):
    """xyz_coding 'ray-depth': later frames are log depth ratios along the fixed camera's rays, so a
    generated point is on its pixel's ray by construction; a reload generates the same bits."""
    from harness.core.api import CameraSpec
    from methods.pointaction.world_geometry import camera_rays, fixed_camera_origin, log_depth_ratio
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig
    from harness.core.geometry import depth_to_xyz

    rng = np.random.default_rng(2)
    c2w = np.eye(4)
    c2w[:3, 3] = [0.1, -0.2, 1.5]
    cam = CameraSpec(np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]]), c2w)
    depth = np.repeat(rng.uniform(1, 3, (2, 1, 32, 32)).astype(np.float32), 9, axis=1)
    depth[:, 4:, 8:16, 8:16] *= 0.5  # a patch comes halfway towards the camera
    xyz = np.stack([[depth_to_xyz(d, cam) for d in clip] for clip in depth]).astype(np.float32)
    ratio = log_depth_ratio(xyz, c2w[:3, 3])
    assert ratio.shape == (2, 8, 32, 32) and np.allclose(ratio[:, 3:, 8:16, 8:16], np.log(0.5), atol=1e-5)
    assert np.abs(ratio[:, :, 20:]).max() < 1e-5
    moved = np.stack([c2w, c2w])
    moved[1, 0, 3] += 0.1
    with pytest.raises(ValueError, match="fixed camera"):
        fixed_camera_origin(moved)
    rgb = rng.integers(0, 255, (2, 9, 32, 32, 3)).astype(np.uint8)
    torch.manual_seed(0)
    wm = PointWorldModel(WorldModelConfig(codec_steps=3, rgb_steps=2, joint_steps=2, spatial_factor=8,
                                                 xyz_coding="ray-depth"))
    with pytest.raises(ValueError, match="cam2world"):
        wm.fit(rgb, xyz, ["lift the cube"] * 2)
    wm.fit(rgb, xyz, ["lift the cube"] * 2, cam2world=np.stack([c2w, c2w]))
    assert np.allclose(wm.origin, c2w[:3, 3]) and wm.motion_scale == pytest.approx(np.log(2), rel=0.01)
    _, x = wm.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=0, camera=cam)
    origin, rays = camera_rays(cam, (32, 32))
    assert np.abs(np.cross(x[1:] - origin, rays)).max() < 1e-4 and np.array_equal(x[0], xyz[0, 0])
    with pytest.raises(ValueError, match="camera="):
        wm.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=0)
    again = _reloaded_generation(wm, tmp_path, rgb[0, 0], xyz[0, 0], "lift the cube", cam)
    assert np.array_equal(x, again)
    with pytest.raises(ValueError, match="xyz_coding"):
        WorldModelConfig(xyz_coding="depth")


def test_log_depth_world_model_codes_every_depth_to_the_same_relative_precision(tmp_path):
    """xyz_coding 'log-depth': later frames as the log ratio of each pixel's depth to the reference's
    (here the demos' median scene), linear in [-1, 1]: an arm coming 10x nearer in front of a far floor is
    coded as far from the ends as a small move, decoded on the rays, and a reload generates the same bits."""
    from harness.core.api import CameraSpec
    from methods.pointaction.world_geometry import camera_rays
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig
    from harness.core.geometry import depth_to_xyz

    rng = np.random.default_rng(4)
    c2w = np.eye(4)
    c2w[:3, 3] = [0.0, 0.1, 1.2]
    cam = CameraSpec(np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]]), c2w)
    scene = rng.uniform(8, 12, (32, 32)).astype(np.float32)  # a far floor
    depth = np.repeat(np.repeat(scene[None, None], 9, 1), 3, 0)
    depth[0, 5:, 4:10, 4:10] = scene[4:10, 4:10] / 10  # clip 0: something comes 10x nearer
    depth[1, 5:, 20:26, 20:26] *= 0.9  # clip 1: a small move
    xyz = np.stack([[depth_to_xyz(d, cam) for d in clip] for clip in depth]).astype(np.float32)
    rgb = rng.integers(0, 255, (3, 9, 32, 32, 3)).astype(np.uint8)
    fit = dict(codec_steps=3, rgb_steps=2, joint_steps=2, spatial_factor=8)
    wm = PointWorldModel(WorldModelConfig(xyz_coding="log-depth", xyz_reference="scene", **fit))
    with pytest.raises(ValueError, match="cam2world"):
        wm.fit(rgb, xyz, ["pick the cube"] * 3)
    torch.manual_seed(0)
    wm.fit(rgb, xyz, ["pick the cube"] * 3, cam2world=np.stack([c2w] * 3))
    assert np.allclose(wm.origin, c2w[:3, 3]) and wm.motion_scale == pytest.approx(np.log(10), rel=0.01)
    code = wm._coded(rgb, xyz)[1][:, :, 1:].numpy()  # (N, 3, T - 1, H, W)
    assert np.allclose(code[0, :, 4:, 4:10, 4:10], -1.0, atol=1e-3)  # log(1 / 10) / log(10)
    assert np.allclose(code[1, :, 4:, 20:26, 20:26], np.log(0.9) / np.log(10), atol=1e-4)
    assert np.abs(code[2]).max() < 1e-5  # nothing moved: zero everywhere
    _, x = wm.generate(rgb[0, 0], xyz[0, 0], "pick the cube", 9, seed=0, camera=cam)
    origin, rays = camera_rays(cam, (32, 32))
    assert np.abs(np.cross(x[1:] - origin, rays)).max() < 1e-3 and np.array_equal(x[0], xyz[0, 0])
    with pytest.raises(ValueError, match="camera="):
        wm.generate(rgb[0, 0], xyz[0, 0], "pick the cube", 9, seed=0)
    again = _reloaded_generation(wm, tmp_path, rgb[0, 0], xyz[0, 0], "pick the cube", cam)
    assert np.array_equal(x, again)
    WorldModelConfig(xyz_coding="log-depth", xyz_reference="first")  # measured from the clip's own frame 0


def test_scene_referenced_world_model_codes_where_things_are_not_how_far_they_moved(tmp_path):
    """xyz_reference 'scene': later frames are coded as changes from the demos' median first frame, so
    a clip whose object leaves for the bare scene codes zero there (first-frame coding codes the move)."""
    from harness.core.api import CameraSpec
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig
    from harness.core.geometry import depth_to_xyz

    rng = np.random.default_rng(3)
    c2w = np.eye(4)
    c2w[:3, 3] = [0.0, 0.1, 1.2]
    cam = CameraSpec(np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]]), c2w)
    scene = rng.uniform(2, 3, (32, 32)).astype(np.float32)
    depth = np.repeat(np.repeat(scene[None, None], 9, 1), 3, 0)
    for k, (r, c) in enumerate([(2, 2), (12, 20), (22, 8)]):  # an object in frame 0, in a new place per clip
        depth[k, 0, r:r + 6, c:c + 6] = 1.0
    xyz = np.stack([[depth_to_xyz(d, cam) for d in clip] for clip in depth]).astype(np.float32)
    rgb = rng.integers(0, 255, (3, 9, 32, 32, 3)).astype(np.uint8)
    poses = np.stack([c2w] * 3)
    fit = dict(codec_steps=3, rgb_steps=2, joint_steps=2, spatial_factor=8)
    wm = PointWorldModel(WorldModelConfig(xyz_reference="scene", dit_prediction="sample",
                                                 latent_stats="position", **fit))
    with pytest.raises(ValueError, match="cam2world"):
        wm.fit(rgb, xyz, ["push the cube"] * 3)
    moved = poses.copy()
    moved[2, 1, 3] += 0.05
    with pytest.raises(ValueError, match="fixed camera"):
        wm.fit(rgb, xyz, ["push the cube"] * 3, cam2world=moved)
    torch.manual_seed(0)
    wm.fit(rgb, xyz, ["push the cube"] * 3, cam2world=poses)
    assert np.allclose(wm.scene, xyz[0, 1], atol=1e-5)  # the median first frame: the bare scene
    assert wm._coded(rgb, xyz)[1][:, :, 1:].abs().max() < 1e-6
    z_rgb, z_xyz = wm.encode(rgb, xyz)  # centred at each latent frame and place (latent_stats "position")
    assert np.shape(wm.stats["xyz_mean"]) == tuple(z_xyz.shape[1:]) and np.shape(wm.stats["xyz_std"]) == (8,)
    assert z_rgb.mean(0).abs().max() < 1e-4 and z_xyz.mean(0).abs().max() < 1e-4
    first = PointWorldModel(WorldModelConfig(**fit))
    first.fit(rgb, xyz, ["push the cube"] * 3, cam2world=poses)
    assert first._coded(rgb, xyz)[1][:, :, 1:].abs().max() > 0.5
    _, x = wm.generate(rgb[0, 0], xyz[0, 0], "push the cube", 9, seed=0, camera=cam)
    assert np.array_equal(x[0], xyz[0, 0]) and np.isfinite(x).all()
    again = _reloaded_generation(wm, tmp_path, rgb[0, 0], xyz[0, 0], "push the cube", cam)
    assert np.array_equal(x, again) and PointWorldModel.load(tmp_path / "wm").dit.cfg.prediction == "sample"
    with pytest.raises(ValueError, match="xyz_reference 'scene'"):
        wm.generate(rgb[0, 0, :16, :16], xyz[0, 0, :16, :16], "push the cube", 9, seed=0)
    with pytest.raises(ValueError, match="latent_stats 'position'"):  # longer than the demos' clips
        wm.generate(rgb[0, 0], xyz[0, 0], "push the cube", 17, seed=0, camera=cam)
    with pytest.raises(ValueError, match="latent_stats"):
        WorldModelConfig(latent_stats="pixel")
    with pytest.raises(ValueError, match="xyz_reference"):
        WorldModelConfig(xyz_reference="median")
    with pytest.raises(ValueError, match="xyz_coding 'change'"):
        WorldModelConfig(xyz_reference="scene", xyz_coding="ray-depth")


def test_snap_to_background_puts_in_between_depths_on_a_surface():
    from harness.core.api import CameraSpec
    from methods.pointaction.world_geometry import camera_rays, snap_to_background, static_background

    cam = CameraSpec(np.array([[10.0, 0, 3], [0, 10.0, 0.5], [0, 0, 1]]), np.eye(4))
    origin, rays = camera_rays(cam, (1, 6))
    d0 = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 2.98])
    background = np.full((1, 6), 3.0, np.float32)
    dp = np.array([1.9, 1.4, 1.1, 0.5, 4.0, 2.5])  # 45 %, 20 %, 5 % of the gap; nearer; beyond; no gap
    first = (origin + d0[None, None, :, None] * rays)[None]
    later = (origin + dp[None, None, :, None] * rays)[None]
    out = snap_to_background(later, first, origin, rays, background, 0.3)
    depth = np.linalg.norm(out - origin, axis=-1)[0, 0, 0]
    assert np.allclose(depth, [3.0, 1.0, 1.1, 0.5, 3.0, 2.5], atol=1e-5)
    assert np.abs(np.cross(out - origin, rays)).max() < 1e-5  # still on the rays
    xyz = np.stack([origin + d[..., None] * rays for d in (np.full((1, 6), 1.0), np.full((1, 6), 3.0))])[None]
    xyz[0, :, 0, 0] = np.nan  # a pixel that never has a return
    bg = static_background(xyz, origin)
    assert bg[0, 0] == 0 and np.allclose(bg[0, 1:], 3.0, atol=1e-5)


def test_world_model_snaps_onto_its_demos_background_and_keeps_it_in_the_checkpoint(tmp_path):
    """A fixed camera's demos give the static background (the farthest depth each pixel shows); with
    background_snap on, generated points are on a surface or left as generated, and a reload generates
    the same bits."""
    from harness.core.api import CameraSpec
    from methods.pointaction.world_geometry import camera_rays
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig
    from harness.core.geometry import depth_to_xyz

    rng = np.random.default_rng(3)
    c2w = np.eye(4)
    c2w[:3, 3] = [0.1, -0.2, 0.3]  # not the origin: the stored centre must be the camera's
    cam = CameraSpec(np.array([[30.0, 0, 16], [0, 30.0, 16], [0, 0, 1]]), c2w)
    depth = np.repeat(rng.uniform(2, 3, (3, 1, 32, 32)).astype(np.float32), 9, axis=1)
    depth[:, :5, 4:12, 4:12] = 1.0  # something in front of the background moves away
    xyz = np.stack([[depth_to_xyz(d, cam) for d in clip] for clip in depth]).astype(np.float32)
    rgb = rng.integers(0, 255, (3, 9, 32, 32, 3)).astype(np.uint8)
    torch.manual_seed(0)
    wm = PointWorldModel(WorldModelConfig(codec_steps=3, rgb_steps=2, joint_steps=2, spatial_factor=8,
                                                 background_snap=0.3))
    wm.fit(rgb, xyz, ["lift the cube"] * 3, cam2world=np.stack([c2w] * 3))
    origin, rays = camera_rays(cam, (32, 32))
    assert np.allclose(wm.background_origin, c2w[:3, 3])
    assert np.allclose(wm.background, np.linalg.norm(xyz - origin, axis=-1).max(axis=(0, 1)), atol=1e-5)
    _, x = wm.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=0, camera=cam)
    d0 = np.linalg.norm(xyz[0, 0] - origin, axis=-1)
    d = np.linalg.norm(x[1:] - origin, axis=-1)
    frac = (d - d0) / (wm.background - d0)
    gap = (wm.background - d0 > 0.05)[None].repeat(8, 0)
    assert gap.sum() > 0 and not ((frac > 0.1) & (frac < 0.3 - 1e-4) & gap).any()  # nothing left mid-gap
    wm.save(tmp_path / "wm")
    again = PointWorldModel.load(tmp_path / "wm")
    assert np.array_equal(again.background, wm.background) and np.array_equal(again.background_origin, c2w[:3, 3])
    c, x_again = again.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=0, camera=cam)
    assert np.array_equal(x_again, x)
    diff = np.abs(c[1:].astype(int) - c[:1]).max(-1)
    threshold = (np.median(diff) + 0.5) / 255  # about half the pixels count as still
    again.cfg = dataclasses.replace(again.cfg, colour_snap=threshold)  # and where the colour stays, the points do
    c, xs = again.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=0, camera=cam)
    still = diff < threshold * 255
    assert 0 < still.sum() < still.size
    assert np.array_equal(xs[1:][still], np.broadcast_to(xyz[0, :1], xs[1:].shape)[still])
    assert np.array_equal(xs[1:][~still], x[1:][~still])
    moved = np.stack([c2w] * 3)
    moved[1, 0, 3] = 0.5
    other = PointWorldModel(wm.cfg)
    other.fit(rgb, xyz, ["lift the cube"] * 3, cam2world=moved, log=lambda m: None)
    assert other.background is None
    with pytest.raises(ValueError, match="background_snap"):
        WorldModelConfig(background_snap=1.5)


def test_still_colour_snap_keeps_the_first_frames_points_where_the_colour_did_not_change():
    from methods.pointaction.world_geometry import still_colour_snap
    from methods.pointaction.world_model import WorldModelConfig

    rng = np.random.default_rng(0)
    rgb = np.full((1, 3, 4, 5, 3), 100, np.uint8)
    rgb[0, 1, 0, 0, 2] = 140  # one channel changes by 40 / 255: moved
    rgb[0, 1, 0, 1, 0] = 110  # by 10 / 255: still, under the threshold 0.1
    rgb[0, 2, 1, :] = 200  # a whole row in frame 2
    first = rng.normal(size=(1, 1, 4, 5, 3)).astype(np.float32)
    later = rng.normal(size=(1, 2, 4, 5, 3)).astype(np.float32)
    out = still_colour_snap(later, first, rgb, 0.1)
    moved = np.zeros((1, 2, 4, 5), bool)
    moved[0, 0, 0, 0] = moved[0, 1, 1, :] = True
    assert np.array_equal(out[moved], later[moved])
    assert np.array_equal(out[~moved], np.broadcast_to(first, later.shape)[~moved])
    assert np.array_equal(still_colour_snap(later, first, rgb, 0.0), later)  # 0: nothing counts as still
    with pytest.raises(ValueError, match="colour_snap"):
        WorldModelConfig(colour_snap=1.0)


def test_still_colour_snap_can_leave_pixels_whose_generated_depth_moved_far():
    """max_log_depth: a pixel of unchanged colour keeps its generated point where that point's depth is
    beyond the log ratio from the first frame's (an arm of the floor's colour that came in front of it)."""
    from methods.pointaction.world_geometry import still_colour_snap
    from methods.pointaction.world_model import WorldModelConfig

    origin = np.zeros(3)
    first = np.zeros((1, 1, 1, 3, 3), np.float32)
    first[..., 2] = 10.0  # three pixels of a floor 10 m along +z
    later = first.copy()
    later[0, 0, 0, 0, 2] = 10.5  # a small depth change: noise on the floor, snapped back
    later[0, 0, 0, 1, 2] = 0.5  # 20x nearer: the arm, kept
    later[0, 0, 0, 2, 2] = 9.0
    rgb = np.full((1, 2, 1, 3, 3), 90, np.uint8)  # no colour changes at all
    out = still_colour_snap(later, first, rgb, 0.1, origin, max_log_depth=0.2)
    assert out[0, 0, 0, 1, 2] == pytest.approx(0.5) and np.allclose(out[0, 0, 0, [0, 2], 2], 10.0)
    assert np.allclose(still_colour_snap(later, first, rgb, 0.1)[..., 2], 10.0)  # colour alone: all back
    with pytest.raises(ValueError, match="origin"):
        still_colour_snap(later, first, rgb, 0.1, max_log_depth=0.2)
    with pytest.raises(ValueError, match="colour_snap_depth"):
        WorldModelConfig(colour_snap_depth=-1.0)


def test_world_model_dit_stages_can_multiply_in_bfloat16(monkeypatch):
    """dit_train_dtype 'bfloat16': both DiT stages (the LoRA adapters too) run their linear layers through
    low_precision's bfloat16 forward; the weights stay float32 and the model comes out plain."""
    from methods.common import low_precision
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig

    calls = {"stage": None, "n": {}, "layers": set()}
    plain = low_precision._linear_bf16

    def counted(self, x):
        calls["n"][calls["stage"]] = calls["n"].get(calls["stage"], 0) + 1
        calls["layers"].add(id(self))
        return plain(self, x)

    monkeypatch.setattr(low_precision, "_linear_bf16", counted)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (2, 9, 32, 32, 3)).astype(np.uint8)
    xyz = rng.normal(size=(2, 9, 32, 32, 3)).astype(np.float32)

    def log(msg):  # the codec and each stage log as they end: the next one's calls count apart
        calls["stage"] = next((nxt for done, nxt in (("  codec", "stage 1"), ("  stage 1", "stage 2"))
                               if msg.startswith(done)), "after")

    for dtype in ("float32", "bfloat16"):
        calls["n"], calls["stage"] = {}, "codec"
        torch.manual_seed(0)
        wm = PointWorldModel(WorldModelConfig(codec_steps=2, rgb_steps=2, joint_steps=2,
                                                     spatial_factor=8, dit_train_dtype=dtype))
        out = wm.fit(rgb, xyz, ["lift the cube"] * 2, log=log)
        assert np.isfinite(out["joint_loss"]).all()
        if dtype == "float32":
            assert calls["n"] == {}
        else:
            assert calls["n"].get("stage 1", 0) > 0 and calls["n"].get("stage 2", 0) > 0
            assert "codec" not in calls["n"]  # the codec has its own switch (codec_train_dtype)
            adapters = {id(m) for n, m in wm.dit.named_modules()
                        if isinstance(m, torch.nn.Linear) and ("lora_A" in n or "lora_B" in n)}
            assert adapters and adapters <= calls["layers"]
        assert all(p.dtype == torch.float32 for p in wm.dit.parameters())
        assert not [m for m in wm.dit.modules() if "forward" in m.__dict__]
    with pytest.raises(ValueError, match="dit_train_dtype 'half'"):
        WorldModelConfig(dit_train_dtype="half")


def test_world_model_dit_size_can_differ_from_the_codecs():
    from dataclasses import replace

    from methods.pointaction.world_model import WorldModelConfig

    small = WorldModelConfig(model="small", codec_channels=32)
    assert small.video().layers == 8 and small.video().latent_channels == small.latent_channels
    mixed = replace(small, dit="tiny")
    assert mixed.video().layers == 4 and mixed.codec() == small.codec()
    with pytest.raises(ValueError, match="dit 'tny'"):
        replace(small, dit="tny")
    assert replace(small, codec_loss="l1").codec().loss == "l1"
    with pytest.raises(ValueError, match="codec_loss 'l2'"):
        replace(small, codec_loss="l2")
    assert replace(small, dit_prediction="sample").video().prediction == "sample"
    assert small.video().prediction == "velocity"  # what a real Wan / LVP checkpoint outputs
    with pytest.raises(ValueError, match="dit_prediction 'x0'"):
        replace(small, dit_prediction="x0")
    with pytest.raises(ValueError, match="lr_schedule 'linear'"):
        replace(small, lr_schedule="linear")


def test_world_model_cosine_schedule_anneals_the_dit_stages(monkeypatch):
    from methods.pointaction import world_model

    lrs = []

    class Recording(torch.optim.AdamW):
        def step(self, closure=None):
            lrs.append(self.param_groups[0]["lr"])
            return super().step(closure)

    monkeypatch.setattr(torch.optim, "AdamW", Recording)
    p = torch.nn.Parameter(torch.ones(3))
    world_model._train([p], 1e-2, 10, iter([(None, None)] * 10), "cosine", lambda idx, txt: (p ** 2).sum())
    cos, lrs[:] = list(lrs), []
    world_model._train([p], 1e-2, 10, iter([(None, None)] * 10), "constant", lambda idx, txt: (p ** 2).sum())
    assert cos[0] == pytest.approx(1e-2) and cos[-1] < 1e-3 and all(a > b for a, b in zip(cos, cos[1:]))
    assert lrs == [pytest.approx(1e-2)] * 10


SUITE = """
name: pa-test
version: 1
capability: policy
tasks: [robosuite/Lift]
regimes: [id]
methods:
  - {{method: pointaction, label: Oracle, variant: oracle-4d, config: {{variant: oracle-4d}}}}
episodes: 1
image_size: [64, 64]
seeds: {{train_start: 0, test_start: 100000}}
profiles:
  ci: {{episodes: 1, model: tiny{demos}}}
"""


def test_training_units_need_demos_and_hash_the_training_seeds(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text(SUITE.format(demos=""))
    with pytest.raises(IncompatibleError, match="needs training: give profile 'ci'.*demos"):
        plan(RunOptions(suite=str(f), profile="ci", results_dir=tmp_path))
    f.write_text(SUITE.format(demos=", demos: 2"))
    p2 = plan(RunOptions(suite=str(f), profile="ci", results_dir=tmp_path))
    f.write_text(SUITE.format(demos=", demos: 3"))
    p3 = plan(RunOptions(suite=str(f), profile="ci", results_dir=tmp_path))
    assert len(p2.trainings) == len(p3.trainings) == 1
    assert p2.units[0].train_seeds == (0, 2) and p2.units[0].config["demos"] == 2
    assert p2.units[0].unit_id != p3.units[0].unit_id  # more demos: another method, another unit
    assert p2.units[0].checkpoint.endswith(f"train-{p2.trainings[0].train_id}")


def test_ablation_suite_profiles_resolve():
    from harness.catalog import SUITES
    from harness.suite import load_suite, resolve

    spec = load_suite(SUITES.get("ablation"))
    assert {m.variant for m in spec.methods} == set(VARIANTS)
    for prof in ("ci", "small", "paper"):
        r = resolve(spec, prof)
        assert r.demos and r.model in ("tiny", "small", "paper")
    assert len(resolve(spec, "small").tasks) >= 3


def test_oracle_episode_end_to_end_and_resume_without_retraining(tmp_path):
    """Record 2 demos, train the tiny decoder, run one oracle-4d episode in robosuite through the
    ee_pose convention (pipelined: training and evaluation in worker processes); the same command
    again, in process, trains nothing and runs nothing."""
    import dataclasses

    f = tmp_path / "s.yaml"
    f.write_text(SUITE.format(demos=", demos: 2"))
    opts = RunOptions(suite=str(f), profile="ci", out=tmp_path / "run", cache_dir=tmp_path / "cache", quiet=True)
    s = run(dataclasses.replace(opts, executor="process", workers=2))
    assert s.ran == 1 and not s.errors
    rec = json.loads((tmp_path / "run" / "episodes.jsonl").read_text().splitlines()[0])
    assert rec["variant"] == "oracle-4d" and rec["policy_info"]["plans"] == 1 and rec["steps"] > 0
    trained = list((tmp_path / "run" / "artifacts").glob("train-*/trained.json"))
    assert len(trained) == 1
    meta = json.loads((trained[0].parent / "components.json").read_text())
    assert set(meta["parts"]) == {"decoder"}  # the oracle needs no world model
    stamp = trained[0].stat().st_mtime_ns
    again = run(opts)
    assert again.ran == 0 and again.skipped == 1 and trained[0].stat().st_mtime_ns == stamp
    assert len(list((tmp_path / "cache" / "demos").iterdir())) == 1
    # Fitting the same config anew finds its parts in the cache and so never reads the demos.
    from harness.core.api import TrainRequest
    from harness.training import parts_cache
    from methods.pointaction.method import PointActionMethod
    from tasks.demos import RecordedDemos

    done = json.loads(trained[0].read_text())
    assert "load_demos_s" in done["timings"]  # the first fit built the decoder from them
    refit = PointActionMethod(PointActionConfig(**done["config"])).fit(TrainRequest(
        task=done["task"], demos=RecordedDemos(Path(done["demos"])), parts=parts_cache(tmp_path / "cache"),
        out=tmp_path / "refit", image_size=tuple(done["image_size"]), seed=done["train_seeds"][0],
        log=lambda m: None))
    assert refit == {}
    assert json.loads((tmp_path / "refit" / "components.json").read_text())["parts"] == meta["parts"]


def test_a_bad_variant_in_a_suite_is_refused_before_anything_runs(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text(SUITE.format(demos=", demos: 2").replace("{variant: oracle-4d}", "{variant: oracle}"))
    with pytest.raises((ConfigError, ValueError), match="oracle-4d"):
        plan(RunOptions(suite=str(f), profile="ci", results_dir=tmp_path))


def test_training_in_worker_processes_reports_each_units_failure(tmp_path):
    """Each task's units train in a spawned worker (the pipelined runner's training pool); a failing
    unit comes back as its traceback, named, and the group's other units still train."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from harness.training import TrainUnit, train_group_in_worker

    def unit(task: str) -> TrainUnit:
        return TrainUnit(f"id-{task}", "pointaction", "Oracle", {"variant": "oracle-4d"}, "h", task, 1, (64, 64),
                         (0, 1))

    groups = [[unit("nowhere/TaskA")], [unit("nowhere/TaskB"), unit("nowhere/TaskC")]]
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        out = [r for f in [pool.submit(train_group_in_worker, g, tmp_path / "run", tmp_path / "cache")
                           for g in groups] for r in f.result()]
    assert sorted(u.task for u, _, _ in out) == ["nowhere/TaskA", "nowhere/TaskB", "nowhere/TaskC"]
    for u, _, err in out:
        assert err and u.task in err
    assert not list((tmp_path / "run").glob("artifacts/train-*/trained.json"))


def test_segmenter_sam3_is_refused_when_the_suite_is_planned(tmp_path):
    """Without SAM 3's package and weights, `segmenter: sam3` is refused before any part trains."""
    f = tmp_path / "s.yaml"
    f.write_text(SUITE.format(demos=", demos: 2").replace(
        "variant: oracle-4d, config: {variant: oracle-4d}",
        "variant: sam3, config: {variant: xyz-robot, segmenter: sam3}"))
    with pytest.raises(IncompatibleError, match=r"segmenter 'sam3': SAM 3 is not installed.*segmenter 'learned'"):
        plan(RunOptions(suite=str(f), profile="ci", results_dir=tmp_path))
    assert not (tmp_path / "cache").exists()
