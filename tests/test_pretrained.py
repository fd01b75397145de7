"""A world model fine-tuned from a pretrained Wan folder (its transformer and VAE), on a tiny random
checkpoint saved in diffusers' format: what a user with real Wan 2.1 / LVP weights points `pretrained` at."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch


@pytest.fixture(scope="module")
def wan_folder(tmp_path_factory):
    from methods.pointaction.pretrained import save_tiny_pretrained

    return save_tiny_pretrained(tmp_path_factory.mktemp("wan"))


def _clips():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (3, 9, 32, 32, 3)).astype(np.uint8)
    xyz = rng.normal(size=(3, 9, 32, 32, 3)).astype(np.float32)
    return rgb, xyz


def _config(folder, **over):
    from methods.pointaction.world_model import WorldModelConfig

    return WorldModelConfig(pretrained=str(folder), xyz_coding="absolute", rgb_steps=0, joint_steps=3,
                                   **over)


def test_pretrained_world_model_fine_tunes_adapters_only_and_reloads_bit_exact(wan_folder, tmp_path):
    from methods.pointaction.world_model import PointWorldModel

    rgb, xyz = _clips()
    torch.manual_seed(0)
    wm = PointWorldModel(_config(wan_folder))
    # The checkpoint's sizes, not the tiny preset's; the codec is its VAE, frozen.
    assert wm.dit.cfg.text_dim == 32 and wm.dit.cfg.latent_channels == 4 and wm.codec.spatial_factor == 4
    base = {n: p.detach().clone() for n, p in wm.dit.named_parameters() if "lora_" not in n and "modality" not in n}
    vae = {n: p.detach().clone() for n, p in wm.codec.named_parameters()}
    out = wm.fit(rgb, xyz, ["lift the cube"] * 3)
    assert np.isfinite(out["joint_loss"]).all() and out["codec_s"] == 0.0
    for n, p in wm.dit.named_parameters():
        if n in base:
            assert torch.equal(p, base[n]), f"{n} of the pretrained transformer changed"
    assert all(torch.equal(p, vae[n]) for n, p in wm.codec.named_parameters())
    r1, x1 = wm.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=3)
    assert r1.shape == (9, 32, 32, 3) and np.array_equal(r1[0], rgb[0, 0]) and np.isfinite(x1).all()

    wm.save(tmp_path / "wm")
    files = sorted(f.name for f in (tmp_path / "wm").iterdir())
    assert "video_model_adapters.safetensors" in files
    assert "codec.safetensors" not in files and "video_model.safetensors" not in files  # the base is not copied
    again = PointWorldModel.load(tmp_path / "wm")
    r2, x2 = again.generate(rgb[0, 0], xyz[0, 0], "lift the cube", 9, seed=3)
    assert np.array_equal(r1, r2) and np.array_equal(x1, x2)


def test_pretrained_world_model_refuses_codings_a_wan_vae_cannot_take(wan_folder):
    from methods.pointaction.world_model import WorldModelConfig

    with pytest.raises(ValueError, match="xyz_coding 'absolute'.*given: \\{'xyz_coding': 'log-depth'"):
        WorldModelConfig(pretrained=str(wan_folder), xyz_coding="log-depth")
    with pytest.raises(ValueError, match="dit_prediction"):
        WorldModelConfig(pretrained=str(wan_folder), xyz_coding="absolute", dit_prediction="sample")


def test_pretrained_folder_without_a_transformer_is_named(tmp_path):
    from methods.pointaction.world_model import PointWorldModel

    with pytest.raises(ValueError, match="no transformer/config.json there; give a diffusers-format"):
        PointWorldModel(_config(tmp_path))


def test_a_fine_tuned_checkpoint_refuses_another_base(wan_folder, tmp_path):
    """Its adapters only mean something on the base they were trained on."""
    import shutil

    from methods.pointaction.world_model import PointWorldModel

    base = tmp_path / "base"
    shutil.copytree(wan_folder, base)
    rgb, xyz = _clips()
    wm = PointWorldModel(_config(base))
    wm.fit(rgb, xyz, ["lift the cube"] * 3)
    wm.save(tmp_path / "wm")
    cfg_file = base / "transformer" / "config.json"
    cfg = json.loads(cfg_file.read_text())
    cfg["rope_max_seq_len"] = 2048  # another checkpoint at the same path
    cfg_file.write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="point `pretrained` at the checkpoint it was trained from"):
        PointWorldModel.load(tmp_path / "wm")


def test_unit_ids_of_the_committed_small_ablation_are_what_the_suite_plans(tmp_path):
    """Config fields added later (pretrained) leave every earlier unit id as it was at their default."""
    from pathlib import Path

    from harness.runner import RunOptions, plan

    root = Path(__file__).resolve().parent.parent
    logged = {json.loads(line)["unit_id"] for line in (root / "results" / "ablation-small" / "episodes.jsonl")
              .read_text().splitlines() if line.strip()}
    planned = {u.unit_id for u in plan(RunOptions(suite="ablation", profile="small", results_dir=tmp_path)).units}
    assert planned == logged


def test_a_suite_fine_tunes_the_world_model_from_a_pretrained_folder(wan_folder, tmp_path):
    """End to end in the ci profile: 2 robosuite demos, the tiny decoder and segmenter, the world model
    from the folder (its VAE and transformer, adapters trained), one generated-points episode; the part's
    key depends on the folder's configs, and the unit on the config's `pretrained`."""
    from harness.runner import RunOptions, plan, run
    from harness.core.identity import config_dict
    from methods.pointaction.method import PointActionConfig

    assert "pretrained" not in config_dict(PointActionConfig())  # at its default: not in any unit id
    assert config_dict(PointActionConfig(pretrained=str(wan_folder)))["pretrained"] == str(wan_folder)
    with pytest.raises(ValueError, match="no such folder"):
        PointActionConfig(pretrained=str(tmp_path / "absent"))
    suite = tmp_path / "s.yaml"
    suite.write_text(f"""
name: pa-pretrained
version: 1
capability: policy
tasks: [robosuite/Lift]
regimes: [id]
methods:
  - {{method: pointaction, label: Ours, variant: xyz-robot, config: {{variant: xyz-robot, pretrained: "{wan_folder}"}}}}
episodes: 1
image_size: [64, 64]
seeds: {{train_start: 0, test_start: 100000}}
profiles:
  ci: {{episodes: 1, demos: 2, model: tiny}}
""")
    opts = RunOptions(suite=str(suite), profile="ci", out=tmp_path / "run", cache_dir=tmp_path / "cache", quiet=True)
    assert plan(opts).units[0].config["pretrained"] == str(wan_folder)
    summary = run(opts)
    assert summary.ran == 1 and not summary.errors
    rec = json.loads((tmp_path / "run" / "episodes.jsonl").read_text().splitlines()[0])
    assert rec["policy_info"]["plans"] >= 1 and rec["policy_info"]["gen_s"] > 0
    (world,) = (tmp_path / "cache" / "components").glob("world-*")
    made = json.loads((world / "made_from.json").read_text())
    assert made["spec"]["pretrained"] == str(wan_folder.resolve()) and made["spec"]["xyz_coding"] == "absolute"
    assert made["spec"]["rgb_steps"] == 0 and made["device"] == "cpu"
    assert (world / "video_model_adapters.safetensors").is_file() and not (world / "codec.safetensors").exists()
