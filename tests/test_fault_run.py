"""Issue 34, end to end: the simulation suite's `ci` profile run by the real CLI under injected faults
(harness/faults.py) -- a simulator crash in one unit, a policy returning NaN in another (a trained
PointAction's), a simulator hanging past the episode's wall-clock limit in a third -- and the whole
harness process SIGKILLed mid-run, then resumed by the same command. Every unit is recorded exactly
once, the three faulted units fail with their machine-readable reasons, and no other unit fails with a
fault's reason.

`make regression` runs this right after `harness regression`, so the ci profile's trained parts
(PointAction's pretrained and post-trained world model, decoder, segmenter, PushCube's demos) are in
results/cache and the run only fits from them and evaluates (about 3 min on 2 busy cores; run alone on
an empty cache it trains them first, about 10 min more). To keep it short it runs three of the
suite's rows (PointAction, Random, Expert) with the process executor; the suite file is a copy of
harness/suites/simulation.yaml with those rows and `episode_timeout_s`, under the same name and
version (unit ids and part keys hash neither the file nor its other rows: the same units, the same parts)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml

from harness.core.errors import FAULT_REASONS
from harness.core.identity import short_hash
from harness.store import EPISODES, read_jsonl

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "results" / "cache"
ROWS = ("PointAction", "Random", "Expert (scripted)")
# The wall-clock limit covers an episode and its scoring: a worker's first unit of a task scores
# action_error against 20 expert runs (the blind floor), 10-30 s on 2 busy cores; no unfaulted unit
# may come near it.
TIMEOUT_S = 60
KILL_AFTER = 10  # records logged before the harness is SIGKILLed
PLAN = [  # (label, task, seed, fault, at_step, the reason its record must give)
    ("Random", "maniskill/PlaceCubeOnTable", 100_003, "sim_crash", 3, "sim_crash"),
    ("PointAction", "maniskill/PushCube", 100_004, "policy_nan", 0, "bad_action"),
    ("Random", "maniskill/PushCube", 100_005, "sim_hang", 5, "sim_hang"),
]
pytestmark = [pytest.mark.regression, pytest.mark.timeout(2400)]


def _suite(tmp_path: Path) -> Path:
    spec = yaml.safe_load((ROOT / "harness" / "suites" / "simulation.yaml").read_text())
    spec["methods"] = [m for m in spec["methods"] if m["label"] in ROWS]
    assert [m["label"] for m in spec["methods"]] == list(ROWS), spec["methods"]
    spec["episode_timeout_s"] = TIMEOUT_S
    path = tmp_path / "simulation.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def _lines(path: Path) -> int:
    """Complete records in episodes.jsonl (a torn last line does not count)."""
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def _group_alive(pgid: int) -> list[int]:
    """Processes of the process group that have not ended (a zombie has)."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            alive.append(int(stat.parent.name))
    return alive


def test_the_simulation_ci_run_survives_faults_and_a_sigkill_and_records_every_unit_once(tmp_path):
    from harness.runner import RunOptions, plan

    suite, out = _suite(tmp_path), tmp_path / "run"
    units = {u.unit_id: u for u in plan(RunOptions(suite=str(suite), profile="ci", cache_dir=CACHE)).units}
    by_key = {(u.label, u.task, u.seed): uid for uid, u in units.items()}
    faulted = {by_key[(label, task, seed)]: reason for label, task, seed, _, _, reason in PLAN}
    assert len(units) == 60 and len(faulted) == 3
    plan_file = tmp_path / "faults.json"
    plan_file.write_text(json.dumps([{"label": label, "task": task, "seed": seed, "fault": fault, "at_step": at}
                                     for label, task, seed, fault, at, _ in PLAN]))
    cmd = [sys.executable, "-m", "harness.cli", "run", "--suite", str(suite), "--profile", "ci", "--out", str(out),
           "--cache-dir", str(CACHE), "--executor", "process", "--workers", "2", "--quiet"]
    env = {**os.environ, "HARNESS_FAULTS": str(plan_file), "PYTHONPATH": str(ROOT)}
    log = open(tmp_path / "first.log", "w")
    t0 = time.monotonic()
    first = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        while first.poll() is None and _lines(out / EPISODES) < KILL_AFTER:
            time.sleep(0.2)
        assert first.poll() is None, f"it ended before the kill:\n{(tmp_path / 'first.log').read_text()[-3000:]}"
        first.send_signal(signal.SIGKILL)  # the harness process alone, as the OOM killer would
        assert first.wait(30) == -signal.SIGKILL
        at_kill = _lines(out / EPISODES)
        assert KILL_AFTER <= at_kill < len(units)
        # Its workers end with it (PR_SET_PDEATHSIG): none goes on writing parts beside the resumed run.
        deadline = time.monotonic() + 30
        while _group_alive(first.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _group_alive(first.pid), "worker processes of the killed run are still running"
    finally:
        try:
            os.killpg(first.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        log.close()
    t_kill = time.monotonic() - t0

    resumed = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=2000)
    wall = time.monotonic() - t0
    assert resumed.returncode == 0, resumed.stdout[-2000:] + resumed.stderr[-4000:]
    assert f"{at_kill} found already logged" in resumed.stdout, resumed.stdout[-2000:]

    recs = read_jsonl(out / EPISODES)
    ids = Counter(r["unit_id"] for r in recs)
    assert not [u for u, n in ids.items() if n > 1], "a unit was recorded twice"
    assert set(ids) == set(units), (f"{len(set(units) - set(ids))} units never recorded, "
                                    f"{len(set(ids) - set(units))} records of units not in the plan")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["units"] == len(units) and manifest["unit_ids_hash"] == short_hash(sorted(ids))
    by_id = {r["unit_id"]: r for r in recs}
    for uid, reason in faulted.items():
        r = by_id[uid]
        assert r["success"] is False and r["failure"] == reason and r.get("fault"), (reason, r)
    assert f"wall-clock limit of {TIMEOUT_S} s" in by_id[by_key[PLAN[2][:3]]]["fault"]
    others = [r for uid, r in by_id.items() if uid not in faulted]
    wrong = [(r["label"], r["task"], r["seed"], r["failure"], r.get("fault")) for r in others
             if r["failure"] in FAULT_REASONS or "fault" in r]
    assert not wrong, f"units failed with a fault's reason that no fault was injected into: {wrong}"
    assert {r["failure"] for r in others} <= {None, "timeout"}
    # The rows still do what they do: the expert succeeds, random mostly does not.
    rate = {lab: sum(r["success"] for r in others if r["label"] == lab) / sum(r["label"] == lab for r in others)
            for lab in ROWS}
    assert rate["Expert (scripted)"] >= 0.9 and rate["Random"] <= 0.3, rate
    print(f"\nfault run: killed at {at_kill}/{len(units)} records after {t_kill:.0f} s; {wall:.0f} s in all")
