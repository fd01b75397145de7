"""The `replay` regime (harness/replay.py): a policy's first chunk from a recorded held-out episode's first
frame, scored against the recording; the route metric; a lab's LeRobot folder named in the suite."""

import json
import shutil

import numpy as np
import pytest

from harness.catalog import METHODS
from harness.core.api import EE_CONTROL, POLICY, ActionChunk, Method, Policy
from harness.core.errors import ConfigError
from harness.episode_metrics import path_error
from harness.replay import recorded_episode
from harness.runner import RunOptions, plan, run

SUITE = """
name: real-replay
version: 1
capability: policy
tasks: [robosuite/Lift@xarm7]
regimes: [replay]
methods:
  - {method: random, label: Random}
episodes: 1
image_size: [32, 32]
seeds: {train_start: 0, test_start: 100000}
profiles:
  ci: {episodes: 1}
"""
ROW = np.array([0.1, 0.0, 0.9, 0.0, 0.0, 0.0, -1.0], np.float32)


class _Fixed(Policy):
    def act(self, obs):
        return ActionChunk(np.repeat(ROW[None], 5, 0), EE_CONTROL, 0.1)


class FixedChunk(Method):
    """Plays one fixed ee_pose chunk whatever it sees: what the metrics of its record must match."""

    name = "random"
    Config = METHODS.get("random").Config
    capabilities = frozenset({POLICY})

    def policy(self, task, episode):
        return _Fixed()


def test_path_error_ignores_timing_and_is_symmetric():
    ref = np.c_[np.linspace(0, 1, 11), np.zeros((11, 2)), np.zeros((11, 4))].astype(np.float32)
    slow = ActionChunk(np.r_[ref[:6], np.repeat(ref[5:6], 5, 0)], EE_CONTROL, 0.1)  # half the route in the time
    out = path_error(slow, np.zeros(3), ref, ref[:, :3])
    assert out["path_error_blind"] == 0.0  # the blind floor here is the route itself
    # the slow chunk covers [0, 0.5]: its points lie on the route (0 one way), the route's far half is 0.05..0.5
    # from it (mean over 11 points: (0.1+0.2+0.3+0.4+0.5)/11); symmetric mean of the two directions
    assert out["path_error"] == pytest.approx((0 + 1.5 / 11) / 2, abs=1e-6)
    assert path_error(ActionChunk(np.zeros((2, 8), np.float32), "pd_joint_pos", 0.1), np.zeros(3), ref, ref) == {}


def test_a_replay_unit_scores_the_first_chunk_against_the_recording(tmp_path, monkeypatch):
    # The blind floor of an untrained method averages this many training seeds' expert runs (20 in runs)
    monkeypatch.setattr("harness.episode.BLIND_SEEDS", 2)
    p = tmp_path / "real-replay.yaml"
    p.write_text(SUITE)
    original = METHODS.get("random")
    METHODS.unregister("random")
    METHODS.register("random", FixedChunk, origin="test")
    try:
        summary = run(RunOptions(suite=str(p), profile="ci", out=tmp_path / "run", quiet=True,
                                 cache_dir=tmp_path / "cache"))
        assert summary.ran == 1 and not summary.errors
        (rec,) = [json.loads(x) for x in (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()]
        assert rec["regime"] == "replay" and rec["success"] is None and rec["failure"] is None
        (unit,) = plan(RunOptions(suite=str(p), profile="ci", out=tmp_path / "run",
                                  cache_dir=tmp_path / "cache")).units
        clip = recorded_episode(unit.replay_source, unit.seed, 0)  # the held-out recording of seed 100000
        want = np.linalg.norm(clip["ee_pose"][:5, :3] - ROW[:3], axis=1).mean()
        assert rec["metrics"]["action_error"] == pytest.approx(want, abs=1e-5)
        assert {"path_error", "action_error_hold", "path_error_blind"} <= set(rec["metrics"])

        # the same recordings as a lab's folder, named in the suite: the same numbers, other unit ids
        lab = tmp_path / "lab"
        shutil.copytree(unit.replay_source and _folder_of(unit), lab)
        q = tmp_path / "lab.yaml"
        q.write_text(SUITE + f"replay_data: {{robosuite/Lift@xarm7: {lab}}}\n")
        run(RunOptions(suite=str(q), profile="ci", out=tmp_path / "lab-run", quiet=True, cache_dir=tmp_path / "cache"))
        (lab_rec,) = [json.loads(x) for x in (tmp_path / "lab-run" / "episodes.jsonl").read_text().splitlines()]
        assert lab_rec["unit_id"] != rec["unit_id"]
        assert lab_rec["metrics"]["action_error"] == pytest.approx(rec["metrics"]["action_error"], abs=1e-9)
    finally:
        METHODS.unregister("random")
        METHODS.register("random", original)


def _folder_of(unit):
    from harness.replay import _folder

    return _folder(unit.replay_source)


def test_replay_data_that_is_not_a_lerobot_folder_is_refused_with_the_field(tmp_path):
    q = tmp_path / "bad.yaml"
    q.write_text(SUITE + "replay_data: {robosuite/Lift@xarm7: no/such/folder}\n")
    with pytest.raises(ConfigError, match=r"replay_data\.robosuite/Lift@xarm7.*not a LeRobot v3 folder"):
        plan(RunOptions(suite=str(q), profile="ci", out=tmp_path / "r"))
    q.write_text(SUITE + f"replay_data: {{robosuite/Lift@kinova3: {tmp_path}}}\n")
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text("{}")
    with pytest.raises(Exception, match="does not evaluate"):
        plan(RunOptions(suite=str(q), profile="ci", out=tmp_path / "r"))
