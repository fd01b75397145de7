"""Peak memory (RSS) of a `small` training run and of one evaluation worker, each in a process of its own.

(a) Training: pi-like (the cheapest learned method: it needs no world model, segmenter or corpus) as the
simulation suite's `small` profile trains it -- one multi-task fit on the seen split's four tasks, 40 demos
each, 64 x 64 images, `model: small` (network, batch, span) -- through harness/training.py `train`, in a
child process, with a fresh cache folder (its demos linked from results/cache/demos, which has them,
read-only; recording them would take most of an hour). Only the step count is cut (`train_steps`, from
the budget's 2,000): the peak comes with the data set, the network, the optimiser's state and one
batch's activations, all there from the first steps on (`rss_samples` shows it flat).
(b) Evaluation: one worker of the process executor (ProcessExecutor(1)) running units of that trained
checkpoint on robosuite/Lift (rendered: pi-like reads images), measured from a child process whose only
children are the pool's (RUSAGE_CHILDREN: its largest child, the worker).

--quick: the simulation suite's `ci` profile instead (PushCube's 20 demos, `model: tiny`).

    .venv/bin/python benchmarks/bench_memory.py [--quick]
"""

from __future__ import annotations

import dataclasses
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

try:
    from benchmarks.runtime_common import ROOT, main, result
except ImportError:  # run as a script: benchmarks/ is sys.path[0]
    from runtime_common import ROOT, main, result

METHOD = "pi-like"
SHARED_CACHE = ROOT / "results" / "cache"
SETTINGS = {  # profile -> (train_steps, tasks of the evaluation units, units)
    "small": (40, ("robosuite/Lift",), 3),
    "ci": (40, ("maniskill/PushCube",), 2),
}


def _plan(profile: str, cache: Path, run_dir: Path):
    from harness.runner import RunOptions, plan

    p = plan(RunOptions(suite="simulation", profile=profile, cache_dir=cache, out=run_dir, quiet=True))
    (train,) = [t for t in p.trainings if t.method == METHOD]
    steps, tasks, n = SETTINGS[profile]
    train = dataclasses.replace(train, config={**train.config, "train_steps": steps})
    units = [u for u in p.units if u.method == METHOD and u.task in tasks and u.regime in ("id",)][:n]
    return train, units


def _maxrss_mib(who: int) -> float:
    return resource.getrusage(who).ru_maxrss / 1024  # Linux: KiB


def child(kind: str, profile: str, cache: str, run_dir: str) -> dict:
    """Runs in a fresh process: the training (kind "train") or one evaluation worker's units ("eval")."""
    from harness.core.identity import short_hash

    train, units = _plan(profile, Path(cache), Path(run_dir))
    t = time.perf_counter()
    if kind == "train":
        from harness.executors import one_thread
        from harness.training import train as fit

        one_thread()  # as a training worker of the process executor (harness/training.py train_group_in_worker)
        folder = fit(train, Path(run_dir), Path(cache), log=lambda *a: print(*a, file=sys.stderr, flush=True))
        meta = json.loads((folder / "trained.json").read_text())
        return {"maxrss_self_mib": _maxrss_mib(resource.RUSAGE_SELF), "wall_s": time.perf_counter() - t,
                "config": train.config, "trained_on": meta["trained_on"], "demos_s": meta["demos_s"],
                "fit_s": meta["fit_s"], "train_id": train.train_id}
    from harness.executors import ProcessExecutor

    units = [dataclasses.replace(u, checkpoint=str(train.folder(Path(run_dir)).resolve())) for u in units]
    outcomes = list(ProcessExecutor(1).map(units))
    bad = [o.error for o in outcomes if o.kind != "ok"]
    if bad:
        raise RuntimeError(f"{len(bad)} evaluation units failed: {bad[0]}")
    return {"maxrss_worker_mib": _maxrss_mib(resource.RUSAGE_CHILDREN),
            "maxrss_parent_mib": _maxrss_mib(resource.RUSAGE_SELF), "wall_s": time.perf_counter() - t,
            "units": [{"task": o.unit.task, "seed": o.unit.seed, "steps": o.record["steps"],
                       "wall_s": o.record["wall_s"]} for o in outcomes],
            "unit_ids_hash": short_hash(sorted(u.unit_id for u in units))}


def _run_child(kind: str, profile: str, cache: Path, run_dir: Path) -> tuple[dict, list]:
    """The child's answer, and its RSS sampled every second (MiB; psutil where installed)."""
    code = ("import json, sys; sys.path.insert(0, {root!r}); from benchmarks.bench_memory import child; "
            "print(json.dumps(child({kind!r}, {profile!r}, {cache!r}, {run!r})))").format(
        root=str(ROOT), kind=kind, profile=profile, cache=str(cache), run=str(run_dir))
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    samples: list = []
    stop = threading.Event()

    def sample() -> None:
        try:
            import psutil
        except ImportError:
            return
        t0 = time.monotonic()
        while not stop.wait(1.0):
            try:
                root = psutil.Process(proc.pid)
                rss = [root.memory_info().rss] + [c.memory_info().rss for c in root.children(recursive=True)]
            except psutil.Error:
                continue
            samples.append((round(time.monotonic() - t0, 1), round(max(rss) / 2**20)))

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out, err = proc.communicate()
    stop.set()
    th.join()
    if proc.returncode != 0:
        raise RuntimeError(f"the {kind} child failed ({proc.returncode}):\n{err[-3000:]}")
    return json.loads(out.strip().splitlines()[-1]), samples


def _fresh_cache(tmp: Path, profile: str) -> Path:
    """A new cache folder whose demos of the training set are links to results/cache's (read only)."""
    from harness.training import demos_folder

    cache = tmp / "cache"
    train, _ = _plan(profile, cache, tmp / "plan")
    missing = []
    for task, version in train.tasks:
        src = demos_folder(SHARED_CACHE, task, version, train.train_seeds, train.image_size)
        if not src.is_dir():
            missing.append(str(src))
            continue
        dst = demos_folder(cache, task, version, train.train_seeds, train.image_size)
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.symlink_to(src.resolve(), target_is_directory=True)
    if missing:
        print(f"bench_memory: {len(missing)} demo folder(s) not in {SHARED_CACHE}; they are recorded first "
              f"(minutes each): {missing}", file=sys.stderr)
    return cache


def _plateau(samples: list, peak: float) -> float | None:
    """When the sampled RSS first came within 5 % of the peak, as a fraction of the run (None: no samples)."""
    if not samples:
        return None
    first = next((t for t, mib in samples if mib >= 0.95 * peak), samples[-1][0])
    return round(first / max(samples[-1][0], 1e-9), 2)


def run(quick: bool = False) -> list[dict]:
    profile = "ci" if quick else "small"
    tmp = Path(tempfile.mkdtemp(prefix="bench-memory-"))
    try:
        cache = _fresh_cache(tmp, profile)
        run_dir = tmp / "run"
        trained, t_samples = _run_child("train", profile, cache, run_dir)
        evaluated, e_samples = _run_child("eval", profile, cache, run_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    train_mib, eval_mib = trained["maxrss_self_mib"], evaluated["maxrss_worker_mib"]
    common = {"suite": "simulation", "profile": profile, "method": METHOD}
    return [
        result("peak_rss_training", round(train_mib, 1), "MiB", "recorded (informational)", True, **common,
               what="peak RSS of the process that ran harness.training.train for the profile's training unit",
               train_steps_run=trained["config"].get("train_steps"), config=trained["config"],
               trained_on=trained["trained_on"], demos_s=trained["demos_s"], fit_s=trained["fit_s"],
               wall_s=round(trained["wall_s"], 1), peak_reached_at_fraction=_plateau(t_samples, train_mib),
               rss_samples=t_samples[::max(1, len(t_samples) // 30)]),
        result("peak_rss_eval_worker", round(eval_mib, 1), "MiB", "recorded (informational)", True, **common,
               what="peak RSS of the one worker of ProcessExecutor(1) running the trained checkpoint's units",
               units=evaluated["units"], parent_mib=round(evaluated["maxrss_parent_mib"], 1),
               wall_s=round(evaluated["wall_s"], 1), rss_samples=e_samples[::max(1, len(e_samples) // 30)]),
    ]


if __name__ == "__main__":
    main(run, __doc__)
