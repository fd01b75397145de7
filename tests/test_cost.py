"""Issue 35: `harness plan` estimates a suite's cost from stored runs' per-unit timings, scaled by the
methods' stated sizes (cost_hints), and prints its assumptions (harness/cost.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from harness.cli import main
from harness.cost import Cluster, cpu_gflops, estimate, format_estimate, hints, measure
from harness.runner import RunOptions, plan

TASK = "maniskill/PickCube"
GFLOPS = 10.0  # the stored timings' machine, stated (the default measures this one)


def rebuilt(seconds: float, at: dict, to: dict, kind: str) -> float:
    """What harness/cost.py makes of `seconds` of network work measured at hints `at`, for hints `to`."""
    calls = "train_steps" if kind == "train" else "eval_calls"
    per_call = max(0.0, seconds - at[kind] / (GFLOPS * 1e9)) / at[calls]
    return to[calls] * per_call + to[kind] / (GFLOPS * 1e9)


def _suite(tmp_path: Path) -> Path:
    body = {"name": "costed", "version": 1, "description": "pi-like at two sizes", "capability": "policy",
            "tasks": [TASK], "regimes": ["id"], "methods": [{"method": "pi-like", "label": "pi (stand-in)"},
                                                           {"method": "random", "label": "Random"}],
            "episodes": 2, "seeds": {"train_start": 0, "test_start": 100000}, "default_profile": "ci",
            "profiles": {"ci": {"episodes": 2, "demos": 4, "model": "tiny"},
                         "small": {"episodes": 10, "demos": 20, "model": "small"}}}
    path = tmp_path / "costed.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def _stored_ci_run(tmp_path: Path, suite: Path) -> Path:
    """What a ci run of the suite logs, with made-up seconds: pi-like 10 s an episode (4 s of it the policy),
    random 3 s, and a 100 s fit after 40 s of demos (4 of them)."""
    p = plan(RunOptions(suite=str(suite), profile="ci", cache_dir=tmp_path / "cache"))
    run = tmp_path / "stored" / "costed-ci"
    run.mkdir(parents=True)
    (run / "manifest.json").write_text(json.dumps({
        "suite": "costed", "profile": "ci", "capability": "policy", "suite_text": suite.read_text(),
        "methods": [{"method": m.method, "label": m.label, "config": m.config} for m in p.resolved.methods]}))
    rows = [{"unit_id": u.unit_id, "suite": "costed", "method": u.method, "label": u.label, "config_hash": u.config_hash,
             "task": u.task, "simulator": u.simulator, "regime": u.regime, "seed": u.seed, "success": False,
             "wall_s": 10.0 if u.method == "pi-like" else 3.0,
             "timings": {"policy_s": 4.0 if u.method == "pi-like" else 0.0}} for u in p.units]
    (run / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (t,) = p.trainings
    (run / "trainings.jsonl").write_text(json.dumps({
        "train_id": t.train_id, "method": t.method, "label": t.label, "task": t.task, "config": t.config,
        "train_seeds": list(t.train_seeds), "image_size": list(t.image_size), "trained_on": [TASK],
        "demos_s": 40.0, "fit_s": 100.0}) + "\n")
    return run


def test_a_larger_profile_is_estimated_from_the_smaller_ones_timings_scaled_by_its_model_size(tmp_path):
    suite = _suite(tmp_path)
    stored = _stored_ci_run(tmp_path, suite)
    ci = plan(RunOptions(suite=str(suite), profile="ci", cache_dir=tmp_path / "cache"))
    small = plan(RunOptions(suite=str(suite), profile="small", cache_dir=tmp_path / "cache"))
    e = estimate(small, measure([stored.parent], GFLOPS), Cluster(nodes=1, cpus_per_node=2))
    assert e.units("eval") == 20 and e.units("train") == 1 and not e.unmeasured
    lines = {(x.kind, x.label): x for x in e.lines}
    size = tuple(small.units[0].image_size)
    (t_ci,), (t_small,) = ci.trainings, small.trainings
    h_ci, h_small = hints("pi-like", t_ci.config, size), hints("pi-like", t_small.config, size)
    assert h_small["train"] > 5 * h_ci["train"]  # the small net, batch and steps are far more work than tiny's
    fit = rebuilt(100.0, h_ci, h_small, "train")
    assert fit > 100.0 * h_small["train_steps"] / h_ci["train_steps"] * 0.99  # at least its steps' overhead
    assert lines[("train", "pi (stand-in)")].cpu_s == pytest.approx(fit)
    u_ci = next(u for u in ci.units if u.method == "pi-like")
    u_small = next(u for u in small.units if u.method == "pi-like")
    policy = rebuilt(4.0, hints("pi-like", u_ci.config, size), hints("pi-like", u_small.config, size), "eval")
    # the simulator's 6 s unscaled, the policy's 4 s rebuilt at the small config; 10 episodes
    assert lines[("eval", "pi (stand-in)")].cpu_s == pytest.approx(10 * (6.0 + policy))
    assert lines[("eval", "Random")].cpu_s == pytest.approx(10 * 3.0)
    assert lines[("demos", "expert demos")].cpu_s == pytest.approx(20 * 40.0 / 4)
    assert e.wall_s == pytest.approx(max(sum(x.cpu_s for x in e.lines) / 2, lines[("train", "pi (stand-in)")].cpu_s))
    assert e.disk["parts_bytes"] == pytest.approx(4 * hints("pi-like", t_small.config, size)["params"])
    text = format_estimate(e)
    assert "assumptions:" in text and "cost_hints" in text and "1 training units, 20 evaluation units" in text


def test_gpus_take_the_networks_share_and_leave_the_simulators_on_cpus(tmp_path):
    suite = _suite(tmp_path)
    stored = _stored_ci_run(tmp_path, suite)
    small = plan(RunOptions(suite=str(suite), profile="small", cache_dir=tmp_path / "cache"))
    cpu = estimate(small, measure([stored.parent], GFLOPS), Cluster(nodes=2, cpus_per_node=8))
    gpu = estimate(small, measure([stored.parent], GFLOPS), Cluster(nodes=2, cpus_per_node=8, gpus_per_node=4,
                                                                    gpu_tflops=0.001))
    c = {(x.kind, x.label): x for x in cpu.lines}
    g = {(x.kind, x.label): x for x in gpu.lines}
    (t,) = small.trainings
    flops = hints("pi-like", t.config, tuple(t.image_size))["train"]
    assert g[("train", "pi (stand-in)")].gpu_s == pytest.approx(flops / 1e9) and g[("train", "pi (stand-in)")].cpu_s == 0
    assert g[("eval", "Random")].gpu_s == 0 and g[("eval", "Random")].cpu_s == c[("eval", "Random")].cpu_s
    u = next(u for u in small.units if u.method == "pi-like")
    net_s = hints("pi-like", u.config, tuple(u.image_size))["eval"] / 1e9
    assert g[("eval", "pi (stand-in)")].gpu_s == pytest.approx(10 * net_s * 0.25)  # a quarter of a GPU an episode
    assert g[("eval", "pi (stand-in)")].cpu_s == pytest.approx(10 * (6.0 + net_s))
    assert "--gpu-tflops" in format_estimate(gpu) and "--gpu-tflops" not in format_estimate(cpu)


def test_this_machines_rate_is_measured():
    assert 0.5 < cpu_gflops(0.2) < 5000


def test_what_no_stored_run_measured_is_said_not_guessed(tmp_path, capsys):
    suite = _suite(tmp_path)
    (tmp_path / "empty").mkdir()
    assert main(["plan", "--suite", str(suite), "--profile", "small", "--timings-from", str(tmp_path / "empty"),
                 "--cache-dir", str(tmp_path / "cache")]) == 0
    out = capsys.readouterr().out
    assert "not measured" in out and "pi (stand-in) (pi-like) training: no stored run has one" in out
    assert main(["plan", "--suite", str(suite), "--timings-from", str(tmp_path / "nowhere")]) == 2
    assert "--timings-from" in capsys.readouterr().err
    assert main(["plan", "--suite", str(suite), "--nodes", "0"]) == 2


def test_the_paper_profile_cost_is_printed_from_the_committed_runs(capsys):
    """The figure a user asks for first: what the paper's simulation suite costs (from results/, whatever is there)."""
    assert main(["plan", "--suite", "simulation", "--profile", "paper", "--nodes", "4", "--cpus-per-node", "32",
                 "--gpus-per-node", "8", "--json"]) == 0
    e = json.loads(capsys.readouterr().out)
    assert e["training_units"] > 0 and e["evaluation_units"] > 1000
    assert e["cpu_hours"] > 0 and e["gpu_hours"] > 0 and e["finite"]
