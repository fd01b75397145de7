"""PointAction's point-to-action decoder on tiny configs: shapes, learning, checkpoints."""

import numpy as np
import pytest
import torch

from methods.common.fps import farthest_point_sample
from methods.pointaction.budgets import BUDGETS
from methods.pointaction.decoder import (DecoderConfig, PointActionDecoder, _windows, augment_points,
                                         decoder_dataset, load_decoder, sample_actions, save_decoder, schedulers,
                                         train_decoder, training_loss)


def synthetic(n=16, cfg=DecoderConfig(state_dim=4), seed=0):
    """Points that move along a line; the action at each step is where the points' centre goes."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-0.3, 0.3, (n, 1, 1, 3))
    vel = rng.uniform(-0.01, 0.01, (n, 1, 1, 3))
    t = np.arange(cfg.chunk)[None, :, None, None]
    cloud = rng.normal(0, 0.02, (n, 1, cfg.n_points, 3))
    points = (start + vel * t + cloud).astype(np.float32)
    actions = np.concatenate([points.mean(2), np.zeros((n, cfg.chunk, cfg.action_dim - 3))], -1).astype(np.float32)
    state = rng.normal(size=(n, cfg.state_dim)).astype(np.float32)
    return cfg, {"robot": points, "actions": actions, "state": state}


def test_shapes_and_paper_size():
    cfg, data = synthetic(n=2)
    model = PointActionDecoder(cfg)
    noisy = torch.randn(2, cfg.chunk, cfg.action_dim)
    out = model(noisy, torch.tensor([3, 50]), torch.as_tensor(data["robot"]), torch.as_tensor(data["state"]))
    assert out.shape == (2, cfg.chunk, cfg.action_dim)
    paper = PointActionDecoder(BUDGETS["paper"].decoder)
    n = sum(p.numel() for p in paper.parameters())
    assert len(paper.blocks) == 6 and paper.cfg.hidden == 256 and paper.cfg.n_points == 512
    assert 3e6 < n < 1e7  # six blocks of width 256


def test_point_encoder_pools_before_its_last_relu_with_the_same_values_and_gradients():
    from methods.common.point_encoder import PointNetEncoder

    torch.manual_seed(0)
    enc = PointNetEncoder((8, 16, 32), out_dim=8)
    x = torch.randn(2, 3, 20, 3, requires_grad=True)
    ours = enc(x)
    (g_ours,) = torch.autograd.grad(ours.square().sum(), x)
    plain = enc.proj(enc.mlp(x).max(dim=-2).values)  # the ReLU on every point, then the max
    (g_plain,) = torch.autograd.grad(plain.square().sum(), x)
    assert torch.equal(ours, plain) and torch.allclose(g_ours, g_plain, atol=1e-6)
    assert g_ours.abs().sum() > 0


def test_augmentation_keeps_shapes_and_moves_points():
    cfg, data = synthetic(n=2)
    p = torch.as_tensor(data["robot"])
    q = augment_points(p, cfg, torch.Generator().manual_seed(0))
    assert q.shape == p.shape and not torch.equal(p, q)


def test_training_lowers_the_loss_and_sampling_follows_the_points():
    torch.manual_seed(0)
    # 16 episodes x 49 frames x 24 points: the per-point MLP dominates CPU time, so keep it small.
    cfg, data = synthetic(n=16, cfg=DecoderConfig(state_dim=4, n_points=24))
    model = PointActionDecoder(cfg)
    model.fit_normalisation(data["actions"], data["state"], data["robot"])
    ddpm, ddim = schedulers(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=cfg.weight_decay)
    batch = {k: torch.as_tensor(v) for k, v in data.items()}
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(120):
        loss = training_loss(model, ddpm, batch, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20])
    pred = sample_actions(model, ddim, batch["robot"][:4], batch["state"][:4], torch.Generator().manual_seed(1))
    assert pred.shape == (4, cfg.chunk, cfg.action_dim)
    err = (pred[..., :3] - batch["actions"][:4, :, :3]).abs().mean().item()
    spread = batch["actions"][..., :3].std().item()
    assert err < spread, f"decoded positions off by {err:.3f} m against a spread of {spread:.3f} m"


def test_windows_take_each_examples_steps_and_its_first_state():
    draw = {"actions": torch.arange(2 * 6, dtype=torch.float32).reshape(2, 6, 1),
            "state": torch.arange(2 * 6, dtype=torch.float32).reshape(2, 6, 1) * 10,
            "robot": torch.arange(2 * 6, dtype=torch.float32).reshape(2, 6, 1, 1).expand(2, 6, 4, 3)}
    out = _windows(draw, torch.tensor([0, 2]), chunk=3)
    assert out["actions"][:, :, 0].tolist() == [[0, 1, 2], [8, 9, 10]]
    assert out["state"][:, 0].tolist() == [0, 80]  # the state of each window's first step
    assert out["robot"].shape == (2, 3, 4, 3) and out["robot"][1, :, 0, 0].tolist() == [8, 9, 10]


def test_windowed_training_with_noise_draws_and_ema():
    """Demo windows longer than the chunk, several noise draws per example, EMA weights: the loss
    falls, and what is kept is the average (not the last step's weights)."""
    torch.manual_seed(0)
    cfg, data = synthetic(n=8, cfg=DecoderConfig(state_dim=4, n_points=16, chunk=12, noise_draws=3))
    long = {"actions": np.concatenate([data["actions"], data["actions"][:, -4:]], 1),
            "robot": np.concatenate([data["robot"], data["robot"][:, -4:]], 1),
            "state": np.repeat(data["state"][:, None], 16, 1)}
    with pytest.raises(ValueError, match="state must be per step"):
        train_decoder(PointActionDecoder(cfg), {**long, "state": data["state"]}, steps=1)
    torch.manual_seed(0)
    model = PointActionDecoder(cfg)
    losses = train_decoder(model, long, steps=80, batch=8)
    assert np.mean(losses[-10:]) < 0.6 * np.mean(losses[:10])
    torch.manual_seed(0)
    raw = PointActionDecoder(DecoderConfig(state_dim=4, n_points=16, chunk=12, noise_draws=3,
                                                  ema_power=0.0))
    assert train_decoder(raw, long, steps=80, batch=8) == losses  # the same run; only what is saved differs
    assert not torch.equal(model.pos, raw.pos)


def test_every_ablation_input_runs_through_the_decoder():
    cfg, data = synthetic(n=2)
    for inputs in (("rgb",), ("scene",), ("robot", "scene"), ("rgb", "robot")):
        model = PointActionDecoder(DecoderConfig(state_dim=4, inputs=inputs))
        feeds = {"robot": torch.as_tensor(data["robot"]), "scene": torch.as_tensor(data["robot"]) * 2,
                 "rgb": torch.rand(2, cfg.chunk, 3, 32, 32) * 2 - 1}
        out = model(torch.randn(2, cfg.chunk, cfg.action_dim), torch.tensor([1, 2]), feeds,
                    torch.as_tensor(data["state"]))
        assert out.shape == (2, cfg.chunk, cfg.action_dim)
        assert len(model.encoders) == len(inputs)
    with pytest.raises(ValueError, match="missing \\['scene'\\]"):
        model = PointActionDecoder(DecoderConfig(state_dim=4, inputs=("robot", "scene")))
        model(torch.randn(1, cfg.chunk, cfg.action_dim), torch.tensor([1]), {"robot": feeds["robot"][:1]},
              torch.as_tensor(data["state"][:1]))
    with pytest.raises(ValueError, match="inputs"):
        DecoderConfig(inputs=("depth",))


def test_frame_width_sets_the_rgb_cnn_and_survives_a_checkpoint(tmp_path):
    cfg = DecoderConfig(state_dim=4, inputs=("rgb",), frame_width=8)
    model = PointActionDecoder(cfg)
    convs = [m for m in model.encoders["rgb"].modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [8, 16, 32]
    save_decoder(model, tmp_path)
    assert load_decoder(tmp_path).cfg.frame_width == 8


def test_save_load_round_trip_is_bit_exact(tmp_path):
    cfg, data = synthetic(n=2)
    model = PointActionDecoder(cfg)
    model.fit_normalisation(data["actions"], data["state"], data["robot"])
    save_decoder(model, tmp_path / "ckpt")
    again = load_decoder(tmp_path / "ckpt")
    for (k, a), (_, b) in zip(model.state_dict().items(), again.state_dict().items()):
        assert torch.equal(a, b), k
    assert not list(tmp_path.glob("**/*.pt")) and not list(tmp_path.glob("**/*.pkl"))


def test_loading_a_mismatched_checkpoint_says_what_differs(tmp_path):
    import json

    cfg, _ = synthetic(n=1)
    save_decoder(PointActionDecoder(cfg), tmp_path / "ckpt")
    conf = json.loads((tmp_path / "ckpt" / "decoder_config.json").read_text())
    conf["hidden"] = 32
    (tmp_path / "ckpt" / "decoder_config.json").write_text(json.dumps(conf))
    with pytest.raises(ValueError, match="checkpoint does not match its config: .*pos"):
        load_decoder(tmp_path / "ckpt")


def test_fps_spreads_points():
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.normal(0, 0.01, (1000, 3)), [[1.0, 0, 0]]]).astype(np.float32)
    s = farthest_point_sample(cloud, 8)
    assert s.shape == (8, 3) and np.isclose(s[:, 0].max(), 1.0)  # the outlier is always picked
    assert farthest_point_sample(cloud[:3], 8).shape == (8, 3)
    assert farthest_point_sample(np.zeros((0, 3)), 4).shape == (4, 3)


def test_fast_fps_picks_the_reference_loops_indices(pickcube_render):
    """Decoders are trained on FPS picks, so the fast loop must pick as the reference does, ties
    included: an exact lattice from every start point, a float32 near-tie, random clouds, and
    rendered frames (all pixels, and the robot's)."""
    from methods.common.fps import fps_indices, fps_indices_reference

    lattice = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3).astype(np.float32) * 0.25
    for start in range(len(lattice)):
        np.testing.assert_array_equal(fps_indices(lattice, 32, start), fps_indices_reference(lattice, 32, start))
    rng = np.random.default_rng(0)
    # Two points whose float32 squared distances from the start differ (3.999999, 3.9999993) and
    # whose distances do not (1.9999998): the reference takes the first; comparing squares, the second.
    near_tie = np.array([[0, 0, 0], [-1.6447535753250122, -1.1320359706878662, -0.1152363270521164],
                         [-1.1833715438842773, -0.5539621710777283, 1.5141853094100952]], np.float32)
    near_tie = np.concatenate([near_tie, rng.normal(0, 0.01, (50, 3)).astype(np.float32)])
    assert fps_indices_reference(near_tie, 8, 0)[1] == 1
    np.testing.assert_array_equal(fps_indices(near_tie, 8, 0), fps_indices_reference(near_tie, 8, 0))
    clouds = [rng.normal(0, 0.1, (int(rng.integers(200, 3000)), 3)).astype(np.float32) for _ in range(5)]
    for seed in (0, 1):
        obs = pickcube_render.reset(seed)
        clouds += [obs.xyz.reshape(-1, 3).astype(np.float32), obs.xyz[obs.robot_mask].astype(np.float32)]
    for cloud in clouds:
        start = int(rng.integers(len(cloud)))
        np.testing.assert_array_equal(fps_indices(cloud, 128, start), fps_indices_reference(cloud, 128, start))


def test_dataset_from_recorded_demos(tmp_path):
    from methods.pointaction import action_space
    from tasks.demos import DemoConfig, RecordedDemos, record_demos
    from tasks.robosuite.tasks import Lift

    record_demos(DemoConfig(task="robosuite/Lift", n=2, image_size=(64, 64)), Lift, tmp_path / "demos",
                 progress=lambda m: None)
    cfg = DecoderConfig()
    data = decoder_dataset(RecordedDemos(tmp_path / "demos").chunks(), ("robot", "scene", "rgb"), cfg.n_points)
    assert data["robot"].shape == (2, 49, cfg.n_points, 3)
    assert data["actions"].shape == (2, 49, action_space.DIM)
    assert data["scene"].shape == (2, 49, cfg.n_points, 3) and data["rgb"].shape == (2, 49, 3, 32, 32)  # RGB down to 32 px
    assert data["state"].shape == (2, 16)
    # the chunk time base: 49 frames 2 control steps apart; the demo ends (success) before the chunk
    # does, so its last frames repeat the final pose
    assert np.allclose(data["actions"][:, -1], data["actions"][:, -2])
    # ground-truth robot points: mostly the arm above the table (the rest is its pedestal)
    assert (data["robot"][..., 2] > 0.8).mean() > 0.5 and np.isfinite(data["robot"]).all()


def test_bfloat16_training_lowers_the_loss_and_leaves_float32_weights():
    """train_dtype "bfloat16": the same steps with bfloat16 products; weights stay float32, the
    forwards are plain again afterwards, and the run differs from float32's only by rounding."""
    _, data = synthetic(n=8, cfg=DecoderConfig(state_dim=4, n_points=16, chunk=12))
    runs = {}
    for dtype in ("float32", "bfloat16"):
        torch.manual_seed(0)
        model = PointActionDecoder(DecoderConfig(state_dim=4, n_points=16, chunk=12, train_dtype=dtype))
        runs[dtype] = (model, train_decoder(model, data, steps=80, batch=8))
    model, losses = runs["bfloat16"]
    assert np.mean(losses[-10:]) < 0.6 * np.mean(losses[:10])
    assert losses != runs["float32"][1] and abs(np.mean(losses) - np.mean(runs["float32"][1])) < 0.1
    assert all(p.dtype == torch.float32 for p in model.parameters())
    assert all("forward" not in m.__dict__ for m in model.modules())
    with pytest.raises(ValueError, match="train_dtype 'float16'"):
        DecoderConfig(train_dtype="float16")
