"""Worker scaling: the `process` executor (harness/executors.py ProcessExecutor, the pool of
harness/worker_pool.py) with 2 workers against 1, on the same evaluation units, in one run.

The units are the smoke suite's ci plan (random and the scripted expert on ManiSkill PickCube and
robosuite Lift, 5 episodes a cell: 20 units, nothing trained), in the order `harness run` hands them
out. Each timing is the whole `map`, pool start-up included (spawning the workers, their imports,
each worker's simulator builds): what a run pays. The records of the two runs must agree.

    .venv/bin/python benchmarks/bench_scaling.py [--quick]
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import threading
import time

try:
    from benchmarks.runtime_common import main, plan_units, result, untrained
except ImportError:  # run as a script: benchmarks/ is sys.path[0]
    from runtime_common import main, plan_units, result, untrained

GOAL_X = 1.7


class ChildCPU:
    """CPU seconds (`seen`) and peak RSS in MiB (`rss`) of each child process of this one, sampled every
    `every` s while it lives (psutil): each worker's last sample, within `every` of its end."""

    def __init__(self, every: float = 0.2) -> None:
        self.every, self.seen, self.rss, self._stop = every, {}, {}, threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def __enter__(self) -> "ChildCPU":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _poll(self) -> None:
        import psutil

        me = psutil.Process()
        while not self._stop.wait(self.every):
            for child in me.children(recursive=True):
                try:
                    t = child.cpu_times()
                    self.seen[child.pid] = t.user + t.system + t.children_user + t.children_system
                    self.rss[child.pid] = max(self.rss.get(child.pid, 0), child.memory_info().rss / 2**20)
                except psutil.Error:
                    pass


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed_map(workers: int, units: list) -> tuple[float, dict, dict, dict]:
    """(wall seconds, records by unit id without timings, per-worker unit counts, CPU seconds) of one
    ProcessExecutor map; CPU: `children` all of its processes' (exact, once reaped), `workers` each
    worker's (sampled)."""
    from harness.episode import without_timings
    from harness.executors import ProcessExecutor

    c0 = children_cpu()
    with ChildCPU() as probe:
        t = time.perf_counter()
        outcomes = list(ProcessExecutor(workers).map(units))
        wall = time.perf_counter() - t
    bad = [o for o in outcomes if o.kind != "ok"]
    if bad:
        raise RuntimeError(f"{len(bad)} units did not finish: {bad[0].error}")
    per_worker: dict = {}
    for o in outcomes:
        per_worker[o.record["worker"]] = per_worker.get(o.record["worker"], 0) + 1
    # simulators built: each worker builds a (task, regime) once, on its first unit of it
    builds = len({(o.record["worker"], o.unit.task, o.unit.regime) for o in outcomes})
    pids = set(per_worker)
    workers = sorted((v for p, v in probe.seen.items() if p in pids), reverse=True)
    rss = sorted((round(v) for p, v in probe.rss.items() if p in pids), reverse=True)
    cpu = {"builds": builds, "children": children_cpu() - c0, "workers": workers, "rss": rss}
    return wall, {o.unit.unit_id: without_timings(o.record) for o in outcomes}, per_worker, cpu


_SPIN = "import time\nt=time.process_time()\nx=0\nwhile time.process_time()-t<{s}: x+=1\nprint(x)"


def machine_parallelism(seconds: float = 3.0) -> float:
    """How many cores this machine gives two CPU-bound processes now: the work two concurrent spinners do
    in `seconds` of CPU each, over one spinner's, scaled by their wall times (2.0 on two free cores)."""
    def spin(n: int) -> float:
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN.format(s=seconds)], stdout=subprocess.DEVNULL)
                 for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t

    one, two = spin(1), spin(2)
    return round(2 * one / two, 3)


def run(quick: bool = False) -> list[dict]:
    units = plan_units("smoke", "ci", where=untrained)
    if quick:  # the robosuite cells alone, 3 episodes each
        units = [u for u in units if u.task == "robosuite/Lift" and u.episode < 3]
    order = (1, 2) if quick else (1, 2, 2, 1)
    walls: dict[int, list[float]] = {1: [], 2: []}
    records, spread, cpu = {}, {}, {1: [], 2: []}
    load = os.getloadavg()[0]
    cores = [machine_parallelism(1.0 if quick else 3.0)]
    for w in order:
        wall, recs, per_worker, used = timed_map(w, units)
        walls[w].append(wall)
        cpu[w].append(used)
        spread.setdefault(w, []).append(sorted(per_worker.values()))
        if records and recs != records:
            raise AssertionError(f"the {w}-worker run's records differ from the first run's")
        records = recs
    cores.append(machine_parallelism(1.0 if quick else 3.0))
    t1, t2 = min(walls[1]), min(walls[2])
    x = t1 / t2
    # What the harness's split of the work allows, whatever else the machine runs: the one worker's CPU
    # seconds over the busiest of the two workers' (pool start-up and simulator builds in both).
    cpu1 = min(c["workers"][0] for c in cpu[1])
    cpu2 = min(c["workers"][0] for c in cpu[2])
    return [result(
        "worker_scaling", round(x, 3), "x", f">= {GOAL_X:g}x (2 workers vs 1)", x >= GOAL_X,
        suite="smoke", profile="ci", units=len(units), tasks=sorted({u.task for u in units}),
        methods=sorted({u.method for u in units}), order=list(order),
        t1_s=round(t1, 2), t2_s=round(t2, 2), walls_s={k: [round(v, 2) for v in vs] for k, vs in walls.items()},
        units_per_worker=spread, cpu_bound_x=round(cpu1 / cpu2, 3),
        cpu_s={k: [{"children": round(c["children"], 2), "workers": [round(v, 2) for v in c["workers"]]} for c in cs]
               for k, cs in cpu.items()},
        simulator_builds={k: [c["builds"] for c in cs] for k, cs in cpu.items()},
        worker_peak_rss_mib={k: [c["rss"] for c in cs] for k, cs in cpu.items()},
        machine_parallelism_before_after=cores, cpus=os.cpu_count(), loadavg_1min_at_start=round(load, 2),
        loadavg_1min_at_end=round(os.getloadavg()[0], 2),
        note="t1 / t2, each the best of its runs; each run a whole ProcessExecutor(workers).map(units), pool "
             "start-up and simulator builds included. cpu_bound_x: the 1-worker run's worker CPU seconds over the "
             "busiest 2-worker run's worker's (what the split allows on 2 free cores); "
             "machine_parallelism: the cores two CPU-bound processes got, before and after (2.0: two free cores)")]


if __name__ == "__main__":
    main(run, __doc__)
