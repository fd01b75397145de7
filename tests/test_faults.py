"""Fault injection (harness/faults.py) on the real path: a real simulator and a real policy, faulted at
a chosen step. Each fault in an episode is one failed episode with its machine-readable reason, never a
crashed run or a silent success; a fault of the harness's own is retried where the suite allows it; and
every unit is recorded exactly once, whichever executor ran it."""

import json
import textwrap
from collections import Counter

import pytest

from harness.core.errors import ConfigError
from harness.faults import load_plan
from harness.runner import RunOptions, run
from harness.store import read_jsonl

SEED0 = 100_000


def _suite(tmp_path, episodes: int, limits: str = "") -> str:
    path = tmp_path / "faults.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: faults
        version: 1
        description: random on PickCube, faulted
        capability: policy
        tasks: [maniskill/PickCube]
        regimes: [id]
        methods:
          - {{method: random, label: Random}}
        episodes: {episodes}
        image_size: [32, 32]
        seeds: {{train_start: 0, test_start: {SEED0}}}
        default_profile: ci
        profiles:
          ci: {{}}
        """) + limits + "\n")
    return str(path)


def _plan(tmp_path, monkeypatch, entries: list[dict]) -> None:
    plan = tmp_path / "faults.json"
    plan.write_text(json.dumps(entries))
    monkeypatch.setenv("HARNESS_FAULTS", str(plan))


def _records(run_dir) -> dict[int, dict]:
    recs = read_jsonl(run_dir / "episodes.jsonl")
    assert len({r["unit_id"] for r in recs}) == len(recs), "a unit was recorded twice"
    return {r["seed"]: r for r in recs}


def test_each_fault_in_an_episode_is_one_failed_episode_with_its_reason(tmp_path, monkeypatch):
    faults = ["sim_crash", "nan_obs", "policy_raise", "policy_nan", "policy_shape", "policy_out_of_box", "sim_hang"]
    _plan(tmp_path, monkeypatch, [{"seed": SEED0 + i, "fault": f, "at_step": 1} for i, f in enumerate(faults)])
    opts = RunOptions(suite=_suite(tmp_path, len(faults) + 1, "episode_timeout_s: 8"), profile="ci",
                      out=tmp_path / "run", cache_dir=tmp_path / "cache", quiet=True)
    summary = run(opts)
    assert not summary.errors and summary.ran == len(faults) + 1
    recs = _records(tmp_path / "run")
    expected = {"sim_crash": "sim_crash", "nan_obs": "nan_obs", "policy_raise": "policy_error",
                "policy_nan": "bad_action", "policy_shape": "bad_action", "policy_out_of_box": "bad_action",
                "sim_hang": "sim_hang"}
    for i, f in enumerate(faults):
        r = recs[SEED0 + i]
        assert r["success"] is False and r["failure"] == expected[f], (f, r)
        assert r["fault"], f  # what happened, in words
    assert recs[SEED0 + 1]["steps"] == 1  # the NaN came back from step 1: nothing after it ran
    assert "wall-clock limit of 8 s" in recs[SEED0 + 6]["fault"]
    unfaulted = recs[SEED0 + len(faults)]
    assert unfaulted["failure"] in (None, "timeout") and "fault" not in unfaulted
    # the same command again: every unit is logged, none runs twice
    assert run(opts).ran == 0


def test_a_worker_that_dies_or_hangs_in_c_fails_its_episode_and_the_run_goes_on(tmp_path, monkeypatch):
    _plan(tmp_path, monkeypatch, [{"seed": SEED0, "fault": "segfault", "at_step": 2},
                                  {"seed": SEED0 + 1, "fault": "sim_hang_hard", "at_step": 1},
                                  {"seed": SEED0 + 2, "fault": "sim_crash", "at_step": 0}])
    opts = RunOptions(suite=_suite(tmp_path, 5, "episode_timeout_s: 6"), profile="ci", out=tmp_path / "run",
                      cache_dir=tmp_path / "cache", quiet=True, executor="process", workers=2)
    summary = run(opts)
    assert not summary.errors and summary.ran == 5
    recs = _records(tmp_path / "run")
    assert recs[SEED0]["failure"] == "worker_died" and "SIGSEGV" in recs[SEED0]["fault"]
    assert recs[SEED0 + 1]["failure"] == "sim_hang" and "killed" in recs[SEED0 + 1]["fault"]
    assert recs[SEED0 + 2]["failure"] == "sim_crash"
    assert all(recs[s]["failure"] in (None, "timeout") for s in (SEED0 + 3, SEED0 + 4))
    assert run(opts).ran == 0


@pytest.mark.parametrize("retries", [0, 1])
def test_a_fault_of_the_harness_own_is_retried_where_the_suite_allows(tmp_path, monkeypatch, retries):
    _plan(tmp_path, monkeypatch, [{"seed": SEED0, "fault": "harness_error", "times": 1}])
    opts = RunOptions(suite=_suite(tmp_path, 2, f"retries: {retries}"), profile="ci", out=tmp_path / "run",
                      cache_dir=tmp_path / "cache", quiet=True)
    summary = run(opts)
    recs = _records(tmp_path / "run")
    if retries:  # the second try passed: one record, no error
        assert not summary.errors and set(recs) == {SEED0, SEED0 + 1}
        assert recs[SEED0]["failure"] in (None, "timeout")
    else:  # left pending, its error logged; never a record
        assert [e for _, e in summary.errors if "injected harness error" in e] and set(recs) == {SEED0 + 1}


def test_a_fault_plan_with_a_bad_entry_names_the_file_and_field(tmp_path):
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps([{"seed": 1, "fault": "sim_crush"}]))
    with pytest.raises(ConfigError, match=r"plan\.json: entry 0: field 'fault'.*'sim_crush'"):
        load_plan(plan)
    plan.write_text(json.dumps([{"seed": "one", "fault": "sim_crash"}]))
    with pytest.raises(ConfigError, match=r"entry 0: field 'seed': expected int"):
        load_plan(plan)


def test_suite_limits_are_checked_and_stay_out_of_unit_ids(tmp_path):
    from harness.runner import plan

    base = plan(RunOptions(suite=_suite(tmp_path, 2), profile="ci", out=tmp_path / "a")).units
    limited = plan(RunOptions(suite=_suite(tmp_path, 2, "episode_timeout_s: 30\nretries: 2"), profile="ci",
                              out=tmp_path / "b")).units
    assert [u.unit_id for u in base] == [u.unit_id for u in limited]
    assert {(u.timeout_s, u.retries) for u in limited} == {(30.0, 2)}
    with pytest.raises(ConfigError, match=r"field 'episode_timeout_s': expected a positive number of seconds"):
        plan(RunOptions(suite=_suite(tmp_path, 2, "episode_timeout_s: -1"), profile="ci", out=tmp_path / "c"))


def test_faults_leave_counts_that_add_up(tmp_path, monkeypatch):
    """A faulted run's table counts the faulted episodes as failures, once each."""
    _plan(tmp_path, monkeypatch, [{"seed": SEED0, "fault": "policy_raise"}])
    run(RunOptions(suite=_suite(tmp_path, 3), profile="ci", out=tmp_path / "run", cache_dir=tmp_path / "cache",
                   quiet=True))
    recs = read_jsonl(tmp_path / "run" / "episodes.jsonl")
    assert Counter(r["failure"] for r in recs)["policy_error"] == 1 and len(recs) == 3
