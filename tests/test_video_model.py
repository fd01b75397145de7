"""The joint RGB-XYZ video model on a tiny random Wan transformer: width concatenation, modality
embedding, shared RoPE, Diffusion-Forcing flow matching."""

import numpy as np
import pytest
import torch

from methods.common.video_model import (JointVideoDiT, VideoModelConfig, diffusion_forcing_levels,
                                             flow_matching_loss)


def latents(b=2, c=4, f=3, h=8, w=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    base = torch.randn(b, c, 1, h, w, generator=g)
    drift = torch.linspace(0, 1, f).view(1, 1, f, 1, 1)
    rgb = base + drift
    return rgb, 0.5 * rgb.flip(-1)  # an XYZ stream that is a function of the RGB one


def train_briefly(model, rgb, xyz, text, steps=40):
    """A short flow-matching run on fixed latents; the per-step losses."""
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(steps):
        loss = flow_matching_loss(model, rgb, xyz, text, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def test_shapes_and_shared_rope():
    cfg = VideoModelConfig.preset("tiny")
    model = JointVideoDiT(cfg)
    rgb, xyz = latents()
    text = torch.randn(2, 5, cfg.text_dim)
    v_rgb, v_xyz = model(rgb, xyz, torch.full((2, 3), 500.0), text)
    assert v_rgb.shape == rgb.shape and v_xyz.shape == xyz.shape
    cos, sin = model.transformer.rope(torch.cat([rgb, xyz], -1))
    grid = cos.reshape(3, 4, 8, -1)  # frames, h / 2, joint w / 2 tokens
    assert torch.equal(grid[:, :, :4], grid[:, :, 4:])  # matching RGB and XYZ tokens share positions
    emb = model.transformer.patch_embedding.modality
    assert emb.shape == (2, cfg.heads * cfg.head_dim) and not emb.any()  # zero-initialised
    n = sum(p.numel() for p in model.parameters())
    assert 5e5 < n < 3e6


def test_flow_matching_with_diffusion_forcing_learns():
    torch.manual_seed(0)
    cfg = VideoModelConfig.preset("tiny")
    model = JointVideoDiT(cfg)
    rgb, xyz = latents(b=4)
    text = torch.zeros(4, 3, cfg.text_dim)
    losses = train_briefly(model, rgb, xyz, text)
    assert np.mean(losses[-10:]) < 0.8 * np.mean(losses[:10])
    assert model.transformer.patch_embedding.modality.abs().sum() > 0  # the modality embedding trains


def test_lora_touches_only_the_adapter_weights():
    from methods.common.video_model import add_lora

    torch.manual_seed(0)
    cfg = VideoModelConfig.preset("tiny")
    model = JointVideoDiT(cfg)
    trainable = add_lora(model, rank=4, alpha=4)
    assert trainable and all("lora_" in n or n.endswith("modality") for n in trainable)
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    rgb, xyz = latents(b=2)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    for _ in range(3):
        loss = flow_matching_loss(model, rgb, xyz, torch.zeros(2, 3, cfg.text_dim), torch.Generator().manual_seed(1))
        opt.zero_grad()
        loss.backward()
        opt.step()
    changed = {n for n, p in model.named_parameters() if not torch.equal(p, before[n])}
    assert changed and changed <= set(trainable)
    assert any("lora_B" in n for n in changed)  # B starts at zero, so the adapter starts as the identity


def test_unipc_rollout_keeps_the_first_frame_and_is_seeded():
    from methods.common.video_model import sample_joint

    torch.manual_seed(0)
    cfg = VideoModelConfig.preset("tiny")
    model = JointVideoDiT(cfg).eval()
    rgb, xyz = latents(b=1)
    text, null = torch.randn(1, 3, cfg.text_dim), torch.zeros(1, 3, cfg.text_dim)
    out = [sample_joint(model, rgb[:, :, :1], xyz[:, :, :1], 3, text, null, steps=4,
                        gen=torch.Generator().manual_seed(7)) for _ in range(2)]
    (r1, x1), (r2, x2) = out
    assert r1.shape == rgb.shape and x1.shape == xyz.shape
    assert torch.equal(r1, r2) and torch.equal(x1, x2)
    assert torch.equal(r1[:, :, :1], rgb[:, :, :1]) and torch.isfinite(r1).all()


def test_guidance_scale_one_is_the_text_branch_alone():
    """At CFG scale 1 the sampler skips the unconditional pass; the rollout is the guided formula's."""
    from methods.common.video_model import sample_joint

    torch.manual_seed(0)
    cfg = VideoModelConfig.preset("tiny")
    model = JointVideoDiT(cfg).eval()
    with torch.no_grad():
        model.transformer.proj_out.weight.normal_(0, 0.5)  # a model whose text and null branches differ
    rgb, xyz = latents(b=1)
    text, null = torch.randn(1, 3, cfg.text_dim), torch.zeros(1, 3, cfg.text_dim)

    def roll(scale):
        return torch.cat(sample_joint(model, rgb[:, :, :1], xyz[:, :, :1], 3, text, null, steps=4, cfg_scale=scale,
                                      gen=torch.Generator().manual_seed(7)), -1)

    one, nearly_one, guided = roll(1.0), roll(1.0 + 1e-6), roll(2.5)
    assert torch.allclose(one, nearly_one, atol=1e-4)
    assert not torch.allclose(one, guided, atol=1e-2)


def test_a_clean_latent_prediction_is_turned_into_the_flow_velocity_and_learns():
    """prediction 'sample': the transformer outputs the clean latent, trained on its error; `velocity`
    maps it to eps - z for the sampler; a short run's loss goes down as the velocity model's does."""
    from methods.common.video_model import MIN_TAU, sample_joint, velocity

    g = torch.Generator().manual_seed(0)
    z, eps = torch.randn(2, 4, 3, 8, 8, generator=g), torch.randn(2, 4, 3, 8, 8, generator=g)
    tau = torch.tensor([[0.0, 0.3, 1.0], [0.5, 0.02, 0.9]])
    tt = tau[:, None, :, None, None]
    noisy = (1 - tt) * z + tt * eps
    v = velocity(z, noisy, tau, "sample")
    ok = (tau >= MIN_TAU)[:, None, :, None, None].expand_as(v)
    assert torch.allclose(v[ok], (eps - z)[ok], atol=1e-5)  # exact wherever tau is not clamped
    assert torch.isfinite(v).all() and torch.equal(velocity(z, noisy, tau, "velocity"), z)
    with pytest.raises(ValueError, match="prediction"):
        VideoModelConfig(prediction="eps")

    torch.manual_seed(0)
    cfg = VideoModelConfig.preset("tiny", prediction="sample")
    model = JointVideoDiT(cfg)
    rgb, xyz = latents(b=4)
    text = torch.zeros(4, 3, cfg.text_dim)
    losses = train_briefly(model, rgb, xyz, text)
    assert np.mean(losses[-10:]) < 0.8 * np.mean(losses[:10])
    r, x = sample_joint(model.eval(), rgb[:1, :, :1], xyz[:1, :, :1], 3, text[:1], text[:1], steps=4, cfg_scale=1.0,
                        gen=torch.Generator().manual_seed(7))
    assert torch.isfinite(r).all() and torch.isfinite(x).all() and torch.equal(r[:, :, :1], rgb[:1, :, :1])


def test_single_frame_history_option():
    """p_single_history 1: every history is the first latent frame alone (what a rollout is given);
    0: the history length is spread over 1 .. F-1 and the draws are those of the option's absence."""
    tau, hist = diffusion_forcing_levels(256, 13, 0.5, torch.Generator().manual_seed(0), p_single_history=1.0)
    assert hist[:, 0].all() and not hist[:, 1:].any() and tau.shape == (256, 13)
    spread = diffusion_forcing_levels(256, 13, 0.5, torch.Generator().manual_seed(0))
    assert set(spread[1].sum(1).tolist()) == set(range(1, 13))
    off = diffusion_forcing_levels(256, 13, 0.5, torch.Generator().manual_seed(0), p_single_history=0.0)
    assert torch.equal(off[0], spread[0]) and torch.equal(off[1], spread[1])
    half = diffusion_forcing_levels(4000, 13, 0.5, torch.Generator().manual_seed(1), p_single_history=0.5)[1]
    assert 0.5 < (half.sum(1) == 1).float().mean() < 0.6  # 0.5 + 0.5 / 12


def test_the_channel_layout_joins_rgb_and_xyz_per_token_and_learns():
    """ChannelJointDiT (the gen4d suite's rgbd-joint): one token holds both modalities; the same losses
    and sampler serve it; a separate XYZ noise level is refused (one level per token)."""
    from methods.common.video_model import ChannelJointDiT, sample_joint

    cfg = VideoModelConfig.preset("tiny")
    model = ChannelJointDiT(cfg)
    assert model.transformer.config.in_channels == 2 * cfg.latent_channels
    rgb, xyz = latents()
    text = torch.randn(2, 5, cfg.text_dim)
    v_rgb, v_xyz = model(rgb, xyz, torch.full((2, 3), 500.0), text)
    assert v_rgb.shape == rgb.shape and v_xyz.shape == xyz.shape
    with pytest.raises(ValueError, match="one noise level"):
        model(rgb, xyz, torch.full((2, 3), 500.0), text, t_xyz=torch.zeros(2, 3))
    losses = train_briefly(model, rgb, xyz, text, steps=40)
    assert np.mean(losses[-10:]) < np.mean(losses[:10])
    out_rgb, out_xyz = sample_joint(model, rgb[:, :, :1], xyz[:, :, :1], 3, text, text * 0, steps=2,
                                    gen=torch.Generator().manual_seed(0))
    assert torch.equal(out_rgb[:, :, :1], rgb[:, :, :1]) and out_xyz.shape == xyz.shape


def test_the_channel_layout_needs_the_first_xyz_given():
    from methods.pointaction.world_model import WorldModelConfig

    with pytest.raises(ValueError, match="layout 'channels'.*first_xyz 'given'"):
        WorldModelConfig(layout="channels", first_xyz="generated")
    with pytest.raises(ValueError, match="layout 'rows'"):
        WorldModelConfig(layout="rows")
    from methods.gen4d.rgbd import RGBDJointConfig

    with pytest.raises(ValueError, match="rgbd-joint first_xyz"):
        RGBDJointConfig(first_xyz="generated")
