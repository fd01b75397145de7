"""The world model under the paper's protocol: post-training a fitted model on another training set, the
first XYZ frame generated from the image alone (first_xyz "generated"), and the camera check that
multi-camera training sets need."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from harness.core.identity import config_dict
from methods.pointaction.budgets import BUDGETS
from methods.pointaction.method import PointActionConfig, _check_cameras
from methods.pointaction.world_model import PointWorldModel, WorldModelConfig

TINY = replace(BUDGETS["tiny"].world, codec_steps=3, rgb_steps=2, joint_steps=3, sample_steps=2)


def _clips(seed: int, n: int = 3, t: int = 9, size: int = 32):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (n, t, size, size, 3), dtype=np.uint8)
    xyz = rng.normal(0, 0.3, (n, t, size, size, 3)).astype(np.float32)
    return rgb, xyz, np.tile(np.eye(4), (n, 1, 1))


@pytest.mark.parametrize("first_xyz", ["given", "generated"])
def test_post_trained_model_generates_from_what_its_option_says(first_xyz):
    rgb, xyz, cam = _clips(0)
    torch.manual_seed(0)
    wm = PointWorldModel(replace(TINY, first_xyz=first_xyz))
    wm.fit(rgb, xyz, ["lift the cube"] * 3, seed=0, log=lambda *a: None, cam2world=cam)
    before = {n: p.detach().clone() for n, p in wm._adapters().items()}
    other_rgb, other_xyz, _ = _clips(1)
    out = wm.post_train(other_rgb, other_xyz, ["stack the cube"] * 3, 2, seed=0, log=lambda *a: None, cam2world=cam)
    assert out["post_loss"] and any(not torch.equal(before[n], p) for n, p in wm._adapters().items())
    a_rgb, a_xyz = wm.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=1)
    b_rgb, b_xyz = wm.generate(rgb[0, 0], xyz[1, 0] + 1.0, "lift the cube", 9, seed=1)
    assert a_xyz.shape == (9, 32, 32, 3) and np.isfinite(a_xyz).all()
    if first_xyz == "given":  # frame 0 is the true one, and the rollout follows it
        np.testing.assert_array_equal(a_xyz[0], xyz[0, 0])
        assert np.abs(a_xyz - b_xyz).max() > 0.1
    else:  # the true first XYZ is not read at all
        np.testing.assert_array_equal(a_xyz, b_xyz)
        np.testing.assert_array_equal(a_rgb, b_rgb)


def test_post_train_needs_a_fitted_model():
    rgb, xyz, cam = _clips(0)
    with pytest.raises(ValueError, match="give it a model that `fit` trained"):
        PointWorldModel(TINY).post_train(rgb, xyz, ["x"] * 3, 1, cam2world=cam)


def test_generated_first_xyz_refuses_settings_that_read_the_true_one():
    with pytest.raises(ValueError, match="first_xyz 'generated'"):
        WorldModelConfig(first_xyz="generated", codec_reference=True)  # the codec would decode beside the true one
    with pytest.raises(ValueError, match="first_xyz"):
        WorldModelConfig(first_xyz="sometimes")
    # at its default the option is not in the config dict: budgets' fingerprints and part keys as before
    assert "first_xyz" not in config_dict(TINY) and "first_xyz" in config_dict(replace(TINY, first_xyz="generated"))
    assert "first_xyz" not in config_dict(PointActionConfig())


def test_clips_from_several_cameras_need_a_camera_free_coding():
    clips = [{"cam2world": np.eye(4)}, {"cam2world": np.eye(4) + np.pad(np.ones((3, 1)), ((0, 1), (3, 0)))}]
    with pytest.raises(ValueError, match="geometry: any-camera"):
        _check_cameras(BUDGETS["small"].world, clips)  # log-depth from one fixed camera
    _check_cameras(BUDGETS["tiny"].world, clips)  # change from each clip's own first frame: fine
