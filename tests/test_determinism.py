"""Issue 34: a unit's episode record depends on the unit alone, not on the process or on what that
process ran before it. The same unit run twice in one process, in a fresh process, and after another
unit in the same simulator (the worker's cached Task: robosuite is built with hard_reset=False, so a
reset that left state behind would show here) gives the same record apart from its timings
(harness/episode.py without_timings).

The record alone says little about an episode of a policy that never succeeds (steps = horizon), so
each episode's trace is compared too: a SHA-256 of every action sent to the simulator and every
observation it returned (proprio, privileged state, images where rendered), taken on the real task the
worker runs the episode in. Units: the smoke suite's ci profile, the scripted expert (no training) on
one ManiSkill3 and one robosuite task; A is seed 100000, B seed 100003."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

from harness.episode import WorkerState, run_unit, without_timings

ROOT = Path(__file__).resolve().parent.parent
TASKS = ("maniskill/PickCube", "robosuite/Lift")
SEED_A, SEED_B = 100_000, 100_003
pytestmark = pytest.mark.timeout(300)


class _Trace:
    """Hashes what goes in and comes out of each episode of a real task: its own reset and step, wrapped on
    the instance (the task keeps its class, which experts and converters look up)."""

    def __init__(self, task) -> None:
        self.digest = hashlib.sha256()
        reset, step = task.reset, task.step

        def traced_reset(seed: int):
            self.digest = hashlib.sha256(str(seed).encode())
            obs = reset(seed)
            self._add(obs)
            return obs

        def traced_step(action, observe: bool = True):
            self.digest.update(np.ascontiguousarray(action, np.float64).tobytes())
            result = step(action, observe=observe)
            self._add(result.obs)
            return result

        task.reset, task.step = traced_reset, traced_step

    def _add(self, obs) -> None:
        self.digest.update(np.ascontiguousarray(obs.proprio).tobytes())
        for key in sorted(obs.privileged or {}):
            self.digest.update(key.encode() + np.ascontiguousarray(obs.privileged[key]).tobytes())
        for arr in (obs.rgb, obs.depth, obs.robot_mask):
            if arr is not None:
                self.digest.update(np.ascontiguousarray(arr).tobytes())


class TracingState(WorkerState):
    """A worker's state whose episode simulators (not the privileged shadow copies) are traced."""

    def __init__(self) -> None:
        super().__init__()
        self.traces: dict[int, _Trace] = {}
        self.last: _Trace | None = None

    def task(self, name, regime, render, image_size, role="episode"):
        task = super().task(name, regime, render, image_size, role)
        if role == "episode":
            if id(task) not in self.traces:
                self.traces[id(task)] = _Trace(task)
            self.last = self.traces[id(task)]
        return task


def _units() -> dict[tuple[str, int], object]:
    from harness.runner import RunOptions, plan

    return {(u.task, u.seed): u for u in plan(RunOptions(suite="smoke", profile="ci")).units if u.method == "expert"}


def run_in_order(keys: list[tuple[str, int]]) -> list[dict]:
    """The records (timings dropped, the trace added) of the units, run in turn by one worker state."""
    units, state, out = _units(), TracingState(), []
    try:
        for key in keys:
            rec = run_unit(units[key], state)
            rec = without_timings(rec)
            out.append({**rec, "trace": state.last.digest.hexdigest()})
    finally:
        state.close()
    return out


def _fresh_process(keys: list[tuple[str, int]]) -> tuple[subprocess.Popen, object]:
    code = textwrap.dedent(f"""
        import json, sys
        sys.path[:0] = [{str(ROOT)!r}, {str(ROOT / "tests")!r}]
        from test_determinism import run_in_order
        print(json.dumps(run_in_order({keys!r})))
    """)
    err = tempfile.TemporaryFile()  # not a pipe: the simulators' log lines must not fill one no one reads yet
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=err, text=True), err


def _result(started: tuple[subprocess.Popen, object]) -> list[dict]:
    proc, err = started
    with err:
        out, _ = proc.communicate(timeout=240)
        if proc.returncode != 0:
            err.seek(0)
            pytest.fail(f"the fresh process failed:\n{err.read().decode(errors='replace')[-3000:]}")
    return json.loads(out.strip().splitlines()[-1])


def test_a_unit_gives_the_same_record_alone_in_a_fresh_process_twice_in_one_and_after_another_unit():
    # B alone, each task in a process of its own (started first: they run while this one works).
    alone = {t: _fresh_process([(t, SEED_B)]) for t in TASKS}
    # A, then B twice, in this process: one worker state, so B runs in the simulator A's episode used.
    here = {t: run_in_order([(t, SEED_A), (t, SEED_B), (t, SEED_B)]) for t in TASKS}
    for t in TASKS:
        (b_alone,) = _result(alone[t])
        a, b_after_a, b_again = here[t]
        assert b_alone["success"] and a["success"], (t, b_alone, a)  # the expert's episodes are real ones
        assert a["trace"] != b_alone["trace"] and a["unit_id"] != b_alone["unit_id"]
        assert b_after_a == b_again, f"{t}: the same unit twice in one process gave two records"
        assert b_after_a == b_alone, (f"{t}: unit B after unit A in one worker differs from B alone in a fresh "
                                      f"process:\n  after A: {b_after_a}\n  alone:   {b_alone}")
