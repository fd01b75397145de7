"""Issue 35: the `ray` executor trains before it evaluates what needs the training, gives the records the
local executor gives (apart from timings), and fails the episode of a Ray worker that dies. Each run starts
its own local Ray instance (num_cpus=2) and shuts it down. The smoke suite through local, process and ray,
with resume: tests/test_runner.py."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from harness.episode import without_timings
from harness.runner import RunOptions, run
from harness.store import read_jsonl

pytest.importorskip("ray", reason="the [ray] extra is not installed (pip install 'pointaction-bench[ray]')")
pytestmark = pytest.mark.timeout(600)


def records(run_dir: Path) -> dict:
    return {r["unit_id"]: without_timings(r) for r in read_jsonl(Path(run_dir) / "episodes.jsonl")}


def _trained_suite(tmp_path: Path) -> Path:
    """pi-like (a trained VLA stand-in) at a tiny budget on one task, beside the untrained expert."""
    body = {"name": "ray-train", "version": 1, "description": "a trained method through Ray",
            "capability": "policy", "tasks": ["maniskill/PickCube"], "regimes": ["id"],
            "methods": [{"method": "pi-like", "label": "pi (stand-in)",
                         "config": {"model": "tiny", "train_steps": 20, "batch": 4}},
                        {"method": "expert", "label": "Expert"}],
            "episodes": 2, "seeds": {"train_start": 0, "test_start": 100000}, "default_profile": "ci",
            "profiles": {"ci": {"episodes": 2, "demos": 2}}}
    path = tmp_path / "ray-train.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def test_a_trained_method_trains_on_ray_before_its_units_and_matches_the_local_run(tmp_path):
    suite = _trained_suite(tmp_path)
    cache = tmp_path / "cache"
    outs = {}
    for executor in ("ray", "local"):  # ray first: it records the demos and trains from an empty cache
        outs[executor] = tmp_path / executor
        summary = run(RunOptions(suite=str(suite), profile="ci", out=outs[executor], executor=executor, workers=2,
                                 cache_dir=cache, quiet=True))
        assert summary.ran == 4 and not summary.errors, (executor, summary.errors)
    assert records(outs["ray"]) == records(outs["local"])
    (trained,) = list((outs["ray"] / "artifacts").glob("train-*/trained.json"))
    meta = json.loads(trained.read_text())
    assert meta["method"] == "pi-like" and meta["trained_on"] == ["maniskill/PickCube"]
    # every pi-like episode finished after its training did
    ends = [r["finished_at"] for r in read_jsonl(outs["ray"] / "episodes.jsonl") if r["method"] == "pi-like"]
    assert len(ends) == 2 and min(ends) >= meta["finished_at"]
    assert len(read_jsonl(outs["ray"] / "trainings.jsonl")) == 1


def test_a_ray_worker_that_dies_fails_its_episode_and_the_run_goes_on(tmp_path, monkeypatch):
    body = {"name": "ray-fault", "version": 1, "description": "a segfault in a Ray worker", "capability": "policy",
            "tasks": ["maniskill/PickCube"], "regimes": ["id"], "methods": [{"method": "expert", "label": "Expert"}],
            "episodes": 3, "seeds": {"train_start": 0, "test_start": 100000}, "default_profile": "ci",
            "profiles": {"ci": {"episodes": 3}}}
    suite = tmp_path / "ray-fault.yaml"
    suite.write_text(yaml.safe_dump(body))
    plan = tmp_path / "faults.json"
    plan.write_text(json.dumps([{"label": "Expert", "seed": 100001, "fault": "segfault"}]))
    monkeypatch.setenv("HARNESS_FAULTS", str(plan))  # the local Ray instance's workers inherit it
    out = tmp_path / "run"
    summary = run(RunOptions(suite=str(suite), profile="ci", out=out, executor="ray", workers=2, quiet=True))
    assert summary.ran == 3 and not summary.errors
    rows = {r["seed"]: r for r in read_jsonl(out / "episodes.jsonl")}
    assert rows[100001]["failure"] == "worker_died" and rows[100001]["success"] is False
    assert rows[100000]["success"] and rows[100002]["success"]  # the other episodes ran to the end


def test_address_without_ray_executor_is_refused(capsys):
    from harness.cli import main

    assert main(["run", "--suite", "smoke", "--profile", "ci", "--address", "auto"]) == 2
    assert "--address is for --executor ray" in capsys.readouterr().err
