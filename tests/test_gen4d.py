"""The gen4d suite's path through the harness: world-model units scored against the recorded episode,
records without success, tables from the run, rerun recordings (`--record`) read back through rerun-sdk."""

import json

import numpy as np
import pytest

from harness.catalog import METHODS
from harness.core.api import WORLD_MODEL, Method, Rollout4D, WorldModel
from harness.recording import read_recording, recording_path
from harness.runner import RunOptions, plan, run
from harness.tables.metric_grid import Gen4DTable
from harness.results import load_source

SUITE = """
name: gen4d
version: 1
capability: world_model
tasks: [maniskill/PushCube]
regimes: [id]
methods:
  - {method: persistence, label: Persistence}
episodes: 1
image_size: [32, 32]
seeds: {train_start: 0, test_start: 100000}
profiles:
  ci: {episodes: 1}
"""


def _suite(tmp_path, text=SUITE):
    p = tmp_path / "gen4d-test.yaml"
    p.write_text(text)
    return p


def test_a_world_model_unit_is_scored_against_the_recording_and_recorded(tmp_path):
    out = tmp_path / "run"
    summary = run(RunOptions(suite=str(_suite(tmp_path)), profile="ci", out=out, quiet=True, record=True,
                             cache_dir=tmp_path / "cache"))
    assert summary.ran == 1 and not summary.errors
    (rec,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert rec["capability"] == "world_model" and rec["success"] is None and rec["has_xyz"]
    m = rec["metrics"]
    # Persistence repeats the true first frame: its geometry beats the blank floor by far, and PSNR is finite
    assert 0 <= m["chamfer_l1"] < m["chamfer_l1_blank"] / 10
    assert m["psnr_blank"] < m["psnr"] < 100 and 0 < m["ssim"] <= 1 and 0 <= m["delta1"] <= 1
    # the recording holds the predicted and the recorded rollouts, 49 frames each
    info = read_recording(recording_path(out, rec["unit_id"]))
    assert info["entities"]["predicted/rgb"] == 49 and info["entities"]["truth/rgb"] == 49
    assert "predicted/points" in info["entities"]
    # the run renders the 4D table, FVD marked missing (no I3D given)
    t = Gen4DTable().build(load_source(str(out)))
    assert ("persistence", "chamfer_l1") in t.values and ("persistence", "fvd") not in t.values
    assert "| Persistence |" in t.markdown and " - |" in t.markdown


class _WrongShape(WorldModel):
    def generate(self, obs, instruction, horizon, seed):
        return Rollout4D(rgb=np.zeros((horizon - 1, *obs.rgb.shape), np.uint8), xyz=None)


class WrongShapeWorld(Method):
    name = "persistence"
    Config = METHODS.get("persistence").Config
    capabilities = frozenset({WORLD_MODEL})
    needs_images = True

    def world_model(self):
        return _WrongShape()


def test_a_rollout_of_the_wrong_length_is_a_unit_error_that_names_the_method(tmp_path):
    original = METHODS.get("persistence")
    METHODS.unregister("persistence")
    METHODS.register("persistence", WrongShapeWorld, origin="test")
    try:
        summary = run(RunOptions(suite=str(_suite(tmp_path)), profile="ci", out=tmp_path / "run", quiet=True,
                                 cache_dir=tmp_path / "cache"))
    finally:
        METHODS.unregister("persistence")
        METHODS.register("persistence", original)
    assert summary.ran == 0 and len(summary.errors) == 1
    assert "method 'persistence'" in summary.errors[0][1] and "(48, 32, 32, 3)" in summary.errors[0][1]
    assert not (tmp_path / "run" / "episodes.jsonl").read_text().strip()  # nothing logged: it stays pending


def test_world_model_units_never_share_an_id_with_policy_episodes(tmp_path):
    policy = _suite(tmp_path, SUITE.replace("capability: world_model", "capability: policy")
                    .replace("method: persistence", "method: expert").replace("name: gen4d", "name: p"))
    world = tmp_path / "w.yaml"
    world.write_text(SUITE.replace("method: persistence", "method: expert"))
    (p_unit,) = plan(RunOptions(suite=str(policy), profile="ci", out=tmp_path / "a")).units
    with pytest.raises(Exception, match="capabilities"):  # the expert has no world model: refused at plan time
        plan(RunOptions(suite=str(world), profile="ci", out=tmp_path / "b"))
    (w_unit,) = plan(RunOptions(suite=str(_suite(tmp_path)), profile="ci", out=tmp_path / "c")).units
    assert p_unit.capability == "policy" and w_unit.capability == "world_model"
    assert p_unit.unit_id != w_unit.unit_id


def test_a_policy_episode_recording_has_the_executed_path(tmp_path):
    text = SUITE.replace("capability: world_model", "capability: policy").replace(
        "method: persistence, label: Persistence", "method: expert, label: Expert").replace("name: gen4d", "name: p")
    out = tmp_path / "run"
    summary = run(RunOptions(suite=str(_suite(tmp_path, text)), profile="ci", out=out, quiet=True, record=True,
                             cache_dir=tmp_path / "cache"))
    assert summary.ran == 1
    (rec,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    info = read_recording(recording_path(out, rec["unit_id"]))
    assert "executed/ee_path" in info["entities"] and "first_frame" in info["entities"]
    assert info["meta"]["success"] == rec["success"]


@pytest.mark.filterwarnings("ignore:`torch.jit.:DeprecationWarning")
def test_fvd_is_computed_per_cell_only_where_an_i3d_is_given(tmp_path, monkeypatch):
    """With a TorchScript model at HARNESS_I3D (here a tiny test stand-in with I3D's calling convention,
    not the I3D) each unit keeps its video features and the cell gets an `fvd`; without one it has none."""
    import torch

    class StandIn(torch.nn.Module):  # a test stand-in, not the I3D: per-channel means and spreads
        def forward(self, x):
            return torch.cat([x.mean(dim=(2, 3, 4)), x.std(dim=(2, 3, 4))], 1)

    model = tmp_path / "stand_in.pt"
    torch.jit.save(torch.jit.script(StandIn()), str(model))
    suite = _suite(tmp_path, SUITE.replace("ci: {episodes: 1}", "ci: {episodes: 3}"))
    monkeypatch.setenv("HARNESS_I3D", str(model))
    run(RunOptions(suite=str(suite), profile="ci", out=tmp_path / "with", quiet=True, cache_dir=tmp_path / "cache"))
    cells = load_source(str(tmp_path / "with")).cells
    (fvd,) = cells[cells["metric"] == "fvd"]["value"]
    assert fvd >= 0 and len(list((tmp_path / "with" / "artifacts" / "i3d").glob("*.npz"))) == 3
    monkeypatch.delenv("HARNESS_I3D")
    run(RunOptions(suite=str(suite), profile="ci", out=tmp_path / "without", quiet=True, cache_dir=tmp_path / "cache"))
    assert "fvd" not in set(load_source(str(tmp_path / "without")).cells["metric"])
