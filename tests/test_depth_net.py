"""The learned depth net (stand-in for Depth-Anything-3) learns depth that is a function of the image."""

import numpy as np
import pytest
import torch

from methods.pointaction.depth_net import DepthNetConfig, LearnedDepth, abs_rel


def synthetic_rgbd(n: int, size: int = 32, seed: int = 0):
    """Smooth random colour images (4x4 noise upsampled) whose depth is 0.5 + 2 * red metres;
    a saturated blue marks "no return" (depth 0), as a sky or a window would."""
    gen = torch.Generator().manual_seed(seed)
    coarse = torch.rand(n, 3, 4, 4, generator=gen)
    img = torch.nn.functional.interpolate(coarse, size=(size, size), mode="bilinear", align_corners=False)
    rgb = (img.permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8)
    depth = (0.5 + 2.0 * rgb[..., 0] / 255.0).astype(np.float32)
    depth[rgb[..., 2] > 235] = 0.0
    return rgb, depth


@pytest.fixture(scope="module")
def data():
    rgb, depth = synthetic_rgbd(76)
    return (rgb[:60], depth[:60]), (rgb[60:], depth[60:])


def test_learned_depth_beats_the_mean_and_round_trips(data, tmp_path):
    (rgb, depth), (test_rgb, test_depth) = data
    assert (depth == 0).any() and (depth > 0).mean() > 0.8
    torch.manual_seed(0)
    net = LearnedDepth(DepthNetConfig())
    losses = net.fit(rgb, depth, steps=150, batch=16, seed=0)
    assert len(losses) == 150 and np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])
    pred = net.predict(test_rgb)
    assert pred.shape == test_depth.shape and pred.dtype == np.float32 and (pred > 0).all()
    baseline = abs_rel(np.full_like(test_depth, depth[depth > 0].mean()), test_depth)
    learned = abs_rel(pred, test_depth)
    print(f"held-out AbsRel: mean-depth {baseline:.3f}, learned {learned:.3f}")
    assert learned < 0.5 * baseline, f"held-out AbsRel {learned:.3f} vs mean-depth {baseline:.3f}"

    net.save(tmp_path / "depth")
    assert (tmp_path / "depth" / "depth_net.safetensors").is_file()
    again = LearnedDepth.load(tmp_path / "depth")
    assert again.cfg == net.cfg
    assert np.array_equal(again.predict(test_rgb), pred)
    assert "stand-in for Depth-Anything-3" in net.name


def test_fit_is_deterministic_given_seed(data):
    (rgb, depth), _ = data
    runs = []
    for _ in range(2):
        torch.manual_seed(1)
        net = LearnedDepth()
        runs.append((net.fit(rgb, depth, steps=5, seed=3), net.predict(rgb[:2])))
    assert runs[0][0] == runs[1][0] and np.array_equal(runs[0][1], runs[1][1])


def test_bad_inputs_and_metric():
    net = LearnedDepth(DepthNetConfig(model="small", width=16, levels=3))
    with pytest.raises(ValueError, match="divisible by 8"):
        net.predict(np.zeros((1, 30, 30, 3), np.uint8))
    with pytest.raises(ValueError, match="does not match"):
        net.fit(np.zeros((2, 32, 32, 3), np.uint8), np.ones((2, 16, 16), np.float32))
    truth = np.array([[1.0, 2.0, 0.0]])
    assert abs_rel(np.array([[1.5, 2.0, 9.0]]), truth) == pytest.approx(0.25)
