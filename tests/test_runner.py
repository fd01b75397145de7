"""End to end on the real simulators: the smoke suite's ci profile, resume, determinism."""

import json
from pathlib import Path

import pytest

from harness.episode import without_timings
from harness.runner import RunOptions, plan, run
from harness.show import cell_table
from harness.store import read_jsonl


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "run"
    summary = run(RunOptions(suite="smoke", profile="ci", out=out, quiet=True))
    return out, summary


def strip(records):
    return {r["unit_id"]: without_timings(r) for r in records}


def test_the_smoke_run_passes_its_committed_reference(smoke_run):
    """The control of tests/test_mutation.py: unbroken, the same check finds no regression."""
    from harness.check import compare_runs, reference_for

    refs = Path(__file__).resolve().parent.parent / "results" / "reference" / "ci"
    checks = compare_runs(reference_for(smoke_run[0], refs), smoke_run[0])
    assert checks and not [c for c in checks if c.regression]


def test_smoke_ci_expert_succeeds_and_random_fails(smoke_run):
    out, summary = smoke_run
    assert summary.total == 20 and summary.ran == 20 and not summary.errors
    table = cell_table([out])
    rates = {(r.label, r.task): r.success_rate for r in table.itertuples()}
    for task in ("maniskill/PickCube", "robosuite/Lift"):
        assert rates[("Expert (scripted)", task)] >= 0.8
        assert rates[("Random", task)] <= 0.2
    for r in table.itertuples():
        assert r.ci_low <= r.success_rate <= r.ci_high


def test_manifest_has_provenance(smoke_run):
    out, _ = smoke_run
    m = json.loads((out / "manifest.json").read_text())
    assert m["suite"] == "smoke" and m["profile"] == "ci" and len(m["suite_sha256"]) == 64
    prov = m["provenance"]
    assert "sha" in prov["git"] and "dirty" in prov["git"]
    assert {"torch", "mujoco", "robosuite", "mani-skill"} <= set(prov["packages"])
    assert prov["cpu"]["torch_capability"] and prov["cpu"]["bf16_kernels"] in (True, False)
    assert m["seeds"]["test"] == [100000 + i for i in range(5)]


def test_same_command_again_does_no_work(smoke_run):
    out, _ = smoke_run
    before = (out / "episodes.jsonl").read_bytes()
    again = run(RunOptions(suite="smoke", profile="ci", out=out, quiet=True))
    assert again.ran == 0 and again.skipped == 20
    assert (out / "episodes.jsonl").read_bytes() == before


@pytest.fixture(scope="module")
def process_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke-process") / "run"
    summary = run(RunOptions(suite="smoke", profile="ci", out=out, executor="process", workers=2, quiet=True))
    assert summary.ran == 20 and not summary.errors
    return out


def test_same_seeds_give_identical_records_apart_from_timings(smoke_run, process_run):
    out, _ = smoke_run
    a, b = strip(read_jsonl(out / "episodes.jsonl")), strip(read_jsonl(process_run / "episodes.jsonl"))
    assert a == b


def test_ray_gives_the_records_of_local_and_process_and_resumes_alike(smoke_run, process_run, tmp_path):
    """Issue 35: the smoke ci suite through a local Ray instance (num_cpus=2), record for record."""
    pytest.importorskip("ray", reason="the [ray] extra is not installed (pip install 'pointaction-bench[ray]')")
    out = tmp_path / "ray-run"
    summary = run(RunOptions(suite="smoke", profile="ci", out=out, executor="ray", workers=2, quiet=True))
    assert summary.ran == 20 and not summary.errors
    rows = read_jsonl(out / "episodes.jsonl")
    assert strip(rows) == strip(read_jsonl(smoke_run[0] / "episodes.jsonl")) == strip(
        read_jsonl(process_run / "episodes.jsonl"))
    assert all(str(r["worker"]).startswith("ray:") for r in rows)
    assert json.loads((out / "manifest.json").read_text())["executor"] == "ray"
    before = (out / "episodes.jsonl").read_bytes()
    again = run(RunOptions(suite="smoke", profile="ci", out=out, executor="ray", workers=2, quiet=True))
    assert again.ran == 0 and again.skipped == 20
    assert (out / "episodes.jsonl").read_bytes() == before


def test_unit_ids_hash_what_determines_the_result():
    units = plan(RunOptions(suite="smoke", profile="ci")).units
    assert len({u.unit_id for u in units}) == len(units) == 20
    # The same unit under another profile (more episodes) keeps its id: seeds are shared.
    small = {u.unit_id for u in plan(RunOptions(suite="smoke", profile="small")).units}
    assert {u.unit_id for u in units} <= small
    assert all(u.seed >= 100000 for u in units)


def test_workers_building_one_part_at_once_build_it_once(tmp_path):
    """Parallel training workers share content-addressed parts: the second waits on the first's lock
    and reuses its folder (without the lock it would build again, or delete the first's half)."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    from harness.parts import atomic_dir

    builds = []

    def build(d):
        builds.append(threading.get_ident())
        time.sleep(0.3)
        (d / "weights").write_text("one")

    with ThreadPoolExecutor(2) as pool:  # flock conflicts between separate open()s, threads included
        out = list(pool.map(lambda _: atomic_dir(tmp_path / "part-abc", build), range(2)))
    assert len(builds) == 1 and out[0] == out[1] == tmp_path / "part-abc"
    assert (tmp_path / "part-abc" / "weights").read_text() == "one"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["part-abc"]  # no half, no lock file left


def test_a_worker_told_not_to_wait_is_refused_a_part_being_built_and_reuses_it_once_built(tmp_path):
    """Under parts_busy_raise, a part whose lock another worker holds raises PartBusy at once (that
    worker takes other work); once the part is built, the same call reuses it without building."""
    import threading
    import time

    from harness.parts import PartBusy, atomic_dir, parts_busy_raise

    started, builds = threading.Event(), []

    def build(d):
        builds.append(1)
        started.set()
        time.sleep(0.5)
        (d / "weights").write_text("one")

    first = threading.Thread(target=atomic_dir, args=(tmp_path / "part-abc", build))
    first.start()
    started.wait(5)
    t0 = time.monotonic()
    with parts_busy_raise(), pytest.raises(PartBusy, match="part-abc"):
        atomic_dir(tmp_path / "part-abc", build)
    assert time.monotonic() - t0 < 0.4  # refused, not waited for
    first.join()
    with parts_busy_raise():
        assert atomic_dir(tmp_path / "part-abc", build) == tmp_path / "part-abc"
    assert len(builds) == 1 and sorted(x.name for x in tmp_path.iterdir()) == ["part-abc"]


def test_a_unit_whose_demos_another_worker_is_recording_comes_back_busy_and_untrained(tmp_path):
    import fcntl

    from harness.parts import PartBusy, lock_file, parts_busy_raise
    from harness.training import TrainUnit, demos_folder, train_group

    u = TrainUnit("id-x", "pointaction", "Ours", {"variant": "xyz-robot"}, "h", "maniskill/PickCube", 1, (64, 64),
                  (0, 1))
    demos = demos_folder(tmp_path / "cache", u.task, u.task_version, u.train_seeds, u.image_size)
    demos.parent.mkdir(parents=True)
    with open(lock_file(demos), "a") as held:  # as the recording worker holds it
        fcntl.flock(held, fcntl.LOCK_EX)
        with parts_busy_raise():
            (out,) = list(train_group([u], tmp_path / "run", tmp_path / "cache"))
    assert out[0] == u and isinstance(out[2], PartBusy) and demos.name in str(out[2])
    assert not demos.exists() and not list((tmp_path / "run").glob("artifacts/train-*/trained.json"))


def test_a_training_job_put_back_goes_behind_the_others_once_then_waits():
    from harness.runner import TrainingQueue
    from harness.training import TrainUnit

    def unit(name: str) -> TrainUnit:
        return TrainUnit(name, "m", name, {}, "h", f"t/{name}", 1, (64, 64), (0, 1))

    a, b, c = unit("a"), unit("b"), unit("c")
    q = TrainingQueue([[a], [b], [c]])
    assert q.pop() == ([a], False) and q.pop() == ([b], False)
    q.put_back([a])  # a met a part another worker is building: c runs first
    assert q.pop() == ([c], False)
    assert q.pop() == ([a], True) and not q  # the second time round it waits for the part


def test_training_jobs_take_tasks_in_turn():
    from harness.runner import round_robin

    assert round_robin([["a1", "a2", "a3"], ["b1"], ["c1", "c2"]]) == [["a1"], ["b1"], ["c1"], ["a2"], ["c2"], ["a3"]]
    assert round_robin([]) == []


PARENT = """
import os, sys, time
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from harness.executors import die_with_parent

if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"),
                               initializer=die_with_parent if sys.argv[1] == "1" else None)
    print(pool.submit(os.getpid).result(), flush=True)
    pool.submit(time.sleep, 60)
    time.sleep(60)
"""


def _alive(pid: int) -> bool:
    from pathlib import Path

    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")  # a zombie has ended; no one may reap it in a container


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("guarded", [True, False])
def test_pool_workers_end_with_the_process_that_started_them(tmp_path, guarded):
    """A run killed with SIGKILL (or SIGTERM) closes no pool; its workers went on training beside the
    next run. With die_with_parent (both of the runner's pools) a busy worker ends with its parent."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    parent = subprocess.Popen([sys.executable, str(script), "1" if guarded else "0"], stdout=subprocess.PIPE,
                              text=True, env=env)
    worker = int(parent.stdout.readline())
    time.sleep(0.5)  # the worker is asleep in its 60 s job
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 10
    while _alive(worker) and time.time() < deadline:
        time.sleep(0.2)
    ended = not _alive(worker)
    if not ended:
        os.kill(worker, signal.SIGKILL)
    assert ended == guarded
