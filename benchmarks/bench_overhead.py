"""Harness overhead per episode: a unit run through the harness's episode machinery (harness/episode.py
`run_unit` on a WorkerState, what the local executor and every pool worker call) against the same
actions stepped directly on the same simulator object, in one process, interleaved.

Like for like: `random` on robosuite/Lift from the smoke suite's ci plan. The harness does not render
for it (random reads no images), so neither side does; the direct loop is the project's task class
alone -- `task.reset(seed)`, then `task.step(action)` (the same env.step and the same Observation the
task wrapper builds) for each of the actions the unit's policy takes (regenerated from its seed, and
checked equal to those the harness executed), stopping at success or the horizon as the harness does.
Without rendering a step is cheapest, so what the harness adds weighs the most. The harness side also
pays for the policy (random's draws): counted as overhead.

    .venv/bin/python benchmarks/bench_overhead.py [--quick]
"""

from __future__ import annotations

import statistics
import time

import numpy as np

try:
    from benchmarks.runtime_common import main, plan_units, result
except ImportError:  # run as a script: benchmarks/ is sys.path[0]
    from runtime_common import main, plan_units, result

GOAL_PCT = 5.0
TASK = "robosuite/Lift"


def policy_actions(unit, spec) -> list[np.ndarray]:
    """The actions `random` takes in the unit's episode: its policy is a function of the seed alone."""
    from harness.catalog import METHODS
    from harness.core.api import Episode

    cls = METHODS.get(unit.method)
    policy = cls(cls.Config(**unit.config)).policy(spec, Episode(unit.seed, None))
    rows = []
    while len(rows) < spec.horizon:
        rows.extend(np.asarray(r, np.float32) for r in policy.act(None).actions)
    return rows[:spec.horizon]


def direct_episode(task, seed: int, actions: list[np.ndarray]) -> tuple[int, bool]:
    """The simulator alone: reset from the seed, step the actions until success or the horizon."""
    task.reset(seed)
    steps, success = 0, False
    for a in actions:
        r = task.step(a, observe=True)
        steps += 1
        if r.success:
            success = True
            break
    return steps, success


def recorded_actions(task, fn) -> list[np.ndarray]:
    """The native actions `fn()` steps `task` with (the instance's step wrapped for the call)."""
    seen, step = [], task.step

    def rec(action, observe=True):
        seen.append(np.array(action, np.float32))
        return step(action, observe=observe)

    task.step = rec
    try:
        fn()
    finally:
        del task.step
    return seen


def attributed(task, fn) -> tuple[float, float]:
    """(CPU seconds of `fn()`, of them those inside the task's reset and step): one episode, so the
    machine's load weighs on both alike. The timing wrapper's own cost counts as the harness's."""
    inner, calls = [0.0], {}
    for name in ("reset", "step"):
        orig = getattr(task, name)

        def timed(*a, _orig=orig, **kw):
            t = time.process_time()
            try:
                return _orig(*a, **kw)
            finally:
                inner[0] += time.process_time() - t

        calls[name] = timed
    for name, f in calls.items():
        setattr(task, name, f)
    try:
        t = time.process_time()
        fn()
        total = time.process_time() - t
    finally:
        for name in calls:
            delattr(task, name)
    return total, inner[0]


def run(quick: bool = False) -> list[dict]:
    from harness.episode import WorkerState, run_unit

    units = plan_units("smoke", "ci", where=lambda u: u.method == "random" and u.task == TASK)
    seeds, repeats = (2, 2) if quick else (4, 4)
    units = units[:seeds]
    state = WorkerState()
    # times[clock][side][seed index]: one entry per repeat
    times = {c: {s: [[] for _ in units] for s in ("harness", "direct")} for c in ("cpu", "wall")}
    try:
        t = time.perf_counter()
        first = run_unit(units[0], state)  # builds the simulator and the method (untimed)
        build_s = time.perf_counter() - t
        (task,) = state.tasks.values()
        spec = task.spec
        actions = {u.unit_id: policy_actions(u, spec) for u in units}
        executed = recorded_actions(task, lambda: run_unit(units[0], state))
        want = actions[units[0].unit_id][:len(executed)]
        if len(executed) != first["steps"] or not all(np.array_equal(a, b) for a, b in zip(executed, want)):
            raise AssertionError("the regenerated actions differ from those the harness executed")
        direct_episode(task, units[0].seed, actions[units[0].unit_id])  # warm the direct path too

        def timed(side: str, i: int, fn):
            c0, w0 = time.process_time(), time.perf_counter()
            out = fn()
            times["cpu"][side][i].append(time.process_time() - c0)
            times["wall"][side][i].append(time.perf_counter() - w0)
            return out

        steps, k = 0, 0
        for _ in range(repeats):
            for i, u in enumerate(units):
                sides = [("harness", lambda: (lambda r: (r["steps"], r["success"]))(run_unit(u, state))),
                         ("direct", lambda: direct_episode(task, u.seed, actions[u.unit_id]))]
                # Alternate which side goes first, so a drift in the machine's load favours neither.
                out = {side: timed(side, i, fn) for side, fn in (sides if k % 2 == 0 else sides[::-1])}
                k += 1
                if out["harness"] != out["direct"]:
                    raise AssertionError(f"seed {u.seed}: harness {out['harness']} vs direct {out['direct']} "
                                         "(steps, success) differ")
                steps += out["harness"][0]
        split = [attributed(task, lambda: run_unit(u, state)) for u in units]
    finally:
        state.close()

    def overhead(clock: str) -> float:
        """(harness - direct) / direct in %, each side's best repeat per seed summed over seeds."""
        h = sum(min(x) for x in times[clock]["harness"])
        d = sum(min(x) for x in times[clock]["direct"])
        return 100 * (h - d) / d

    def paired_median(clock: str) -> float:
        pairs = [(a - b) / b for hs, ds in zip(times[clock]["harness"], times[clock]["direct"])
                 for a, b in zip(hs, ds)]
        return 100 * statistics.median(pairs)

    pct = overhead("cpu")
    rounded = {c: {s: [[round(v, 4) for v in r] for r in per] for s, per in sides.items()}
               for c, sides in times.items()}
    return [result(
        "harness_overhead", round(pct, 2), "%", f"< {GOAL_PCT:g} %", pct < GOAL_PCT,
        method="random", task=TASK, render=False, seeds=[u.seed for u in units], repeats=repeats, steps=steps,
        note=("(harness - direct) / direct of this process's CPU seconds, each side's best of `repeats` episodes "
              "per seed, summed over seeds; sides interleaved, the first alternating. CPU time, not wall: "
              "the machine is shared, and a wall clock counts the time other processes held the core"),
        wall_pct=round(overhead("wall"), 2),
        # one harness episode a seed, its CPU time split into the simulator's (reset + step) and the rest
        attributed_pct=round(100 * sum(t - i for t, i in split) / sum(i for _, i in split), 2),
        cpu_paired_median_pct=round(paired_median("cpu"), 2),
        wall_paired_median_pct=round(paired_median("wall"), 2),
        harness_cpu_ms_per_step=round(1e3 * sum(map(sum, times["cpu"]["harness"])) / steps, 3),
        direct_cpu_ms_per_step=round(1e3 * sum(map(sum, times["cpu"]["direct"])) / steps, 3),
        first_unit_with_build_s=round(build_s, 2), seconds=rounded)]


if __name__ == "__main__":
    main(run, __doc__)
