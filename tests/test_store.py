import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from harness.core.errors import StoreError
from harness.store import EPISODES, RunStore, load_runs, read_jsonl, validate_records

MANIFEST = {"suite": "s", "suite_version": 1, "suite_sha256": "abc", "profile": "ci"}


def rec(uid, success=True, **kw):
    return {"unit_id": uid, "method": "m", "label": "M", "task": "t", "regime": "id", "seed": 1,
            "success": success, "steps": 3, **kw}


def test_manifest_first_then_append_and_resume(tmp_path):
    root = tmp_path / "run"
    with RunStore.open(root, MANIFEST, {"argv": ["x"]}) as s:
        assert (root / "manifest.json").exists()
        s.append(rec("a"))
        s.append(rec("b", success=False))
    with RunStore.open(root, MANIFEST, {"argv": ["x"]}) as s:
        assert s.done_ids() == {"a", "b"}
        with pytest.raises(StoreError, match="already logged"):
            s.append(rec("a"))
    assert len(read_jsonl(root / "invocations.jsonl")) == 2


def test_resume_refuses_a_different_run(tmp_path):
    root = tmp_path / "run"
    RunStore.open(root, MANIFEST, {}).close()
    with pytest.raises(StoreError, match="profile: folder has 'ci', command asks 'small'"):
        RunStore.open(root, {**MANIFEST, "profile": "small"}, {})


def test_extend_grows_a_run_with_an_edited_suites_units_and_keeps_its_log(tmp_path):
    root = tmp_path / "run"
    with RunStore.open(root, MANIFEST, {}) as s:
        s.append(rec("a"))
        s.append(rec("b"))
    edited = {**MANIFEST, "suite_sha256": "def", "unit_ids_hash": "h2"}
    with pytest.raises(StoreError, match="--extend adds the units"):  # not without asking
        RunStore.open(root, edited, {})
    with RunStore.open(root, edited, {}, extend={"a", "b", "c"}) as s:
        assert s.done_ids() == {"a", "b"}
        s.append(rec("c"))
    assert json.loads((root / "manifest.json").read_text())["suite_sha256"] == "def"
    assert [m["suite_sha256"] for m in read_jsonl(root / "manifests.jsonl")] == ["abc"]
    assert read_jsonl(root / "invocations.jsonl")[-1]["extended_from"] == "abc"
    assert [r["unit_id"] for r in read_jsonl(root / EPISODES)] == ["a", "b", "c"]
    # an edit that changed a logged unit, or another profile, is not an extension
    with pytest.raises(StoreError, match="1 logged unit.*not in the new plan"):
        RunStore.open(root, {**edited, "suite_sha256": "ghi"}, {}, extend={"a", "c"})
    with pytest.raises(StoreError, match="only within one suite name, version and profile"):
        RunStore.open(root, {**edited, "profile": "small"}, {}, extend={"a", "b", "c"})
    with RunStore.open(root, edited, {}) as s:  # the folder is as it was: resumable as the new run
        assert s.done_ids() == {"a", "b", "c"}


def test_torn_last_line_is_dropped_and_reruns(tmp_path):
    root = tmp_path / "run"
    with RunStore.open(root, MANIFEST, {}) as s:
        s.append(rec("a"))
    with open(root / EPISODES, "a") as fh:  # what a SIGKILL mid-write leaves behind
        fh.write(json.dumps(rec("b"))[:25])
    with RunStore.open(root, MANIFEST, {}) as s:
        assert s.done_ids() == {"a"}
        s.append(rec("b"))
    lines = (root / EPISODES).read_text().splitlines()
    assert [json.loads(x)["unit_id"] for x in lines] == ["a", "b"]


def test_second_writer_is_refused(tmp_path):
    root = tmp_path / "run"
    first = RunStore.open(root, MANIFEST, {})
    try:
        code = ("import sys; sys.path.insert(0, %r)\n"
                "from harness.store import RunStore\n"
                "RunStore.open(%r, %r, {})\n") % (str(Path(__file__).parent.parent), str(root), MANIFEST)
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert proc.returncode != 0 and "another harness process" in proc.stderr
    finally:
        first.close()


def test_loader_and_validation(tmp_path):
    root = tmp_path / "run"
    with RunStore.open(root, MANIFEST, {}) as s:
        s.append(rec("a", timings={"sim_s": 1.0}))
        s.append(rec("b", success=False))
    df = load_runs([root])
    assert list(df["unit_id"]) == ["a", "b"] and df["success"].tolist() == [True, False]
    assert "timings.sim_s" in df.columns and (df["run_id"] == "run").all()
    bad = [rec("a"), {**rec("c"), "seed": "7"}]
    with pytest.raises(StoreError, match=r"record 2: 'seed' should be int"):
        validate_records(Path("f.jsonl"), bad)
    with pytest.raises(StoreError, match="record 2 repeats unit a"):
        validate_records(Path("f.jsonl"), [rec("a"), rec("a")])
    with pytest.raises(StoreError, match="record 1 has no 'steps'"):
        validate_records(Path("f.jsonl"), [{k: v for k, v in rec("a").items() if k != "steps"}])


KILL_SUITE = """
name: killtest
version: 1
tasks: [robosuite/Lift]
methods:
  - {method: expert, label: E}
  - {method: random, label: R}
episodes: 4
profiles:
  ci: {episodes: 4}
"""


def _episodes(path: Path) -> list[dict]:
    return read_jsonl(path) if path.exists() else []


def test_sigkill_mid_run_then_resume_has_every_unit_exactly_once(tmp_path):
    """A real `harness run` killed with SIGKILL twice, at different points, then resumed."""
    from harness.runner import RunOptions, plan

    suite = tmp_path / "kill.yaml"
    suite.write_text(textwrap.dedent(KILL_SUITE))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "harness.cli", "run", "--suite", str(suite), "--profile", "ci",
           "--out", str(out), "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent.parent)}
    for kill_after in (1, 4):
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        deadline = time.time() + 240
        while len(_episodes(out / EPISODES)) < kill_after and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = len(_episodes(out / EPISODES))
    assert 4 <= before < 8, f"the kills should land mid-run (had {before} of 8 episodes)"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    ids = [r["unit_id"] for r in _episodes(out / EPISODES)]
    expected = {u.unit_id for u in plan(RunOptions(suite=str(suite), profile="ci", out=out)).units}
    assert len(ids) == len(set(ids)) == 8 and set(ids) == expected
    invocations = read_jsonl(out / "invocations.jsonl")
    assert len(invocations) == 3


@pytest.mark.parametrize("field, value, message", [
    ("variant", [], "'variant' should be a string or a number"),
    ("profile", {"a": 1}, "'profile' should be a string or a number"),
    ("suite_version", True, "'suite_version' should be a string or a number"),
    ("run_id", "x", "has a 'run_id' field"),
])
def test_a_record_whose_grouping_fields_cannot_be_grouped_is_refused_by_name(tmp_path, field, value, message):
    """Found by tests/test_fuzz_inputs.py: a list in `variant` reached pandas' groupby (TypeError), and a
    record's own `run_id` clashed with the column load_runs adds (ValueError)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / EPISODES).write_text(json.dumps(rec("a")) + "\n" + json.dumps(rec("b", **{field: value})) + "\n")
    with pytest.raises(StoreError, match=message) as err:
        load_runs([run])
    assert "line 2" in str(err.value) and str(run / EPISODES) in str(err.value)
