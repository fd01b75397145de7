"""Plugins through real distributions: the README's example method, installed from its own pyproject,
joins a suite and runs; a plugin whose name collides is reported and the other plugins still load."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import harness_cmd

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "docs" / "examples" / "my_plugin"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The example installed as pip installs it (its dist-info and entry points), into a folder of its own."""
    import shutil

    src, site = tmp_path_factory.mktemp("src") / "my_plugin", tmp_path_factory.mktemp("site")
    shutil.copytree(EXAMPLE, src)  # a build writes beside its sources: not in the repository
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--no-index", "--target", str(site), str(src)], check=True, capture_output=True)
    return site


def _env(*paths: Path) -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(map(str, paths))}


def test_the_example_plugin_is_a_real_distribution_with_an_entry_point(site):
    eps = list(site.glob("my_harness_plugin-*.dist-info/entry_points.txt"))
    assert eps and "mean-chunk = mean_chunk:MeanChunk" in eps[0].read_text()
    out = subprocess.run(harness_cmd("list", "methods"), env=_env(site), capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and "mean-chunk" in out.stdout
    bare = subprocess.run(harness_cmd("list", "methods"), capture_output=True, text=True, cwd=ROOT)
    assert "mean-chunk" not in bare.stdout  # it is the installed distribution that registers it


def test_the_example_plugin_joins_its_suite_and_runs(site, tmp_path):
    out = subprocess.run(harness_cmd("run", "--suite", str(EXAMPLE / "suite.yaml"), "--profile", "ci",
                                     "--out", str(tmp_path / "run"), "--cache-dir", str(tmp_path / "cache"), "--quiet"),
                         env=_env(site), capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    recs = [json.loads(line) for line in (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()]
    by = {}
    for r in recs:
        by.setdefault(r["method"], []).append(r)
    assert sorted(by) == ["expert", "mean-chunk", "random"] and all(len(v) == 2 for v in by.values())
    assert all(r["success"] for r in by["expert"]) and all(r["chunks"] >= 1 for r in by["mean-chunk"])
    assert "Mean demo chunk" in out.stdout  # the run's table
    trained = json.loads(next((tmp_path / "run" / "artifacts").glob("train-*/trained.json")).read_text())
    assert trained["method"] == "mean-chunk" and trained["timings"] == {"demos": 2}


def test_the_example_task_joins_a_suite_and_its_expert_succeeds(site, tmp_path):
    listed = subprocess.run(harness_cmd("list", "tasks"), env=_env(site), capture_output=True, text=True, cwd=ROOT)
    assert "mylab/LiftHigh" in listed.stdout and "lift the red cube 10 cm off the table" in listed.stdout
    out = subprocess.run(harness_cmd("run", "--suite", str(EXAMPLE / "lift_high_suite.yaml"), "--profile", "ci",
                                     "--out", str(tmp_path / "run"), "--quiet"),
                         env=_env(site), capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    rec = json.loads((tmp_path / "run" / "episodes.jsonl").read_text().splitlines()[0])
    assert rec["task"] == "mylab/LiftHigh" and rec["success"]


def _fake_dist(root: Path, name: str, entry_points: str) -> Path:
    """A distribution put on the path with its dist-info (what an installer leaves)."""
    info = root / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)
    return root


def test_a_colliding_plugin_is_reported_and_the_others_still_load(site, tmp_path):
    clash = _fake_dist(tmp_path / "clash", "clash_plugin",
                       "[harness.methods]\nrandom = methods.reference.random_policy:RandomMethod\n")
    out = subprocess.run(harness_cmd("list", "methods"), env=_env(site, clash), capture_output=True, text=True,
                         cwd=ROOT)
    assert out.returncode == 0
    assert "mean-chunk" in out.stdout and "random" in out.stdout
    assert "plugin clash_plugin" in out.stderr and "'random'" in out.stderr and "not loaded" in out.stderr
