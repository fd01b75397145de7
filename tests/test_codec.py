"""Latent codecs: the Wan VAE code path on a tiny random config, and the light codec learning."""

import numpy as np
import pytest
import torch

from methods.common.codec import LightCodec, LightCodecConfig, WanVAECodec


@pytest.fixture(scope="module")
def videos():
    """Four 9-frame 64x64 clips of an expert episode of robosuite/Lift, in [-1, 1]."""
    from harness.catalog import TASKS
    from harness.core.registry import import_target
    from tasks.base import TaskOptions

    cls = TASKS.get("robosuite/Lift")
    task = cls(TaskOptions(render=True, image_size=(64, 64)))
    obs = task.reset(3)
    pol = import_target(cls.expert, "e")(cls, task.spec, 3, **cls.expert_args)
    pol.reset(obs)
    frames = []
    for _ in range(36):
        frames.append(obs.rgb)
        obs = task.step(pol.act(obs).actions[0]).obs
    task.close()
    x = torch.as_tensor(np.stack(frames), dtype=torch.float32).permute(3, 0, 1, 2) / 127.5 - 1  # (3, 36, H, W)
    return torch.stack([x[:, i:i + 9] for i in (0, 9, 18, 27)])


def test_wan_vae_code_path_on_a_tiny_random_config(videos):
    codec = WanVAECodec.tiny()
    z = codec.encode(videos[:1])
    assert z.shape == (1, 4, 5, 16, 16) and codec.temporal_factor == 2 and codec.spatial_factor == 4
    assert codec.decode(z).shape == videos[:1].shape
    assert not any(p.requires_grad for p in codec.parameters())  # frozen, as in the paper
    with pytest.raises(ValueError, match="1 \\+ k \\* 2 frames"):
        codec.encode(videos[:1, :, :8])


def test_light_codec_shapes_learning_and_checkpoint(videos, tmp_path):
    torch.manual_seed(0)
    codec = LightCodec(LightCodecConfig(channels=16, latent_channels=8, temporal_factor=4, spatial_factor=4))
    z = codec.encode(videos)
    assert z.shape == (4, 8, 3, 16, 16)
    assert codec.decode(z).shape == videos.shape
    losses = codec.fit(videos, steps=60)
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    codec.save(tmp_path / "codec")
    again = LightCodec.load(tmp_path / "codec")
    with torch.no_grad():
        assert torch.equal(again.encode(videos), codec.encode(videos))


def test_light_codec_with_a_reference_frame(videos, tmp_path):
    """A codec that decodes with the clip's first frame: it needs that frame (and a plain codec
    refuses one), it learns, and its checkpoint round-trips bit for bit."""
    torch.manual_seed(0)
    codec = LightCodec(LightCodecConfig(channels=16, latent_channels=8, spatial_factor=4, reference=True))
    ref = videos[:, :, 0]
    z = codec.encode(videos)
    assert codec.decode(z, ref).shape == videos.shape
    with pytest.raises(ValueError, match="first frame"):
        codec.decode(z)
    with pytest.raises(ValueError, match="without reference"):
        LightCodec(LightCodecConfig(channels=16, latent_channels=8, spatial_factor=4)).decode(z, ref)
    losses = codec.fit(videos, steps=60, references=ref)
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    codec.save(tmp_path / "codec")
    again = LightCodec.load(tmp_path / "codec")
    with torch.no_grad():
        assert torch.equal(again.decode(z, ref), codec.decode(z, ref))


def test_light_codec_l1_loss_learns_and_a_bad_loss_is_refused(videos):
    torch.manual_seed(0)
    with pytest.raises(ValueError, match="light codec loss 'l2'.*'l1', 'mse'"):
        LightCodecConfig(loss="l2")
    codec = LightCodec(LightCodecConfig(channels=16, latent_channels=8, spatial_factor=4, loss="l1"))
    losses = codec.fit(videos, steps=60)
    with torch.no_grad():
        l1 = torch.nn.functional.l1_loss(codec.decode(codec.encode(videos)), videos).item()
    assert np.mean(losses[-5:]) < 0.6 * np.mean(losses[:5])
    assert abs(l1 - np.mean(losses[-5:])) < 0.5 * l1  # the loss it reports is the L1 reconstruction error


@pytest.mark.parametrize("reference", [False, True])
def test_light_codec_skips_padding_without_changing_the_result(videos, reference):
    """encode/decode drop frame 0's padding copies inside the network (every layer but the temporal
    one works per frame): the same numbers as padding the input and cutting the output."""
    torch.manual_seed(0)
    codec = LightCodec(LightCodecConfig(channels=16, latent_channels=8, spatial_factor=4, reference=reference))
    s = codec.temporal_factor
    padded = torch.cat([videos[:, :, :1].expand(-1, -1, s - 1, -1, -1), videos], dim=2)
    ref = videos[:, :, 0] if reference else None
    with torch.no_grad():
        z = codec.encode(videos)
        assert torch.allclose(z, codec.enc(padded), atol=1e-5)
        full = codec.dec(z)
        if reference:
            full = codec.head(torch.cat([full, codec.ref(ref)[:, :, None].expand(-1, -1, full.shape[2], -1, -1)], 1))
        assert torch.allclose(codec.decode(z, ref), torch.tanh(full[:, :, s - 1:]), atol=1e-5)


def test_light_codec_trains_in_bfloat16_and_refuses_other_dtypes(videos, tmp_path):
    with pytest.raises(ValueError, match="train_dtype 'float16'"):
        LightCodecConfig(train_dtype="float16")
    torch.manual_seed(0)
    codec = LightCodec(LightCodecConfig(channels=16, latent_channels=8, spatial_factor=4, loss="l1",
                                        train_dtype="bfloat16"))
    # one clip at 32 x 32: bfloat16 matmuls are emulated on CPUs without AVX-512 BF16 (15x float32)
    losses = codec.fit(torch.nn.functional.avg_pool3d(videos[:1], (1, 2, 2)), steps=60)
    assert np.mean(losses[-5:]) < 0.6 * np.mean(losses[:5])
    assert all(p.dtype == torch.float32 for p in codec.parameters())  # autocast: the weights stay float32
    codec.save(tmp_path / "codec")
    assert LightCodec.load(tmp_path / "codec").cfg.train_dtype == "bfloat16"
