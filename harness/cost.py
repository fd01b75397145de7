"""`harness plan`: what a suite at a profile will cost before it is launched -- its training and evaluation
units, their CPU- and GPU-hours, the disk for parts, demos and logs, and the wall time on a stated
cluster -- estimated from the per-unit timings stored with earlier runs, with every assumption printed.

Where the timings come from: every run folder found under the given roots (default results/): each
evaluation unit's `wall_s` and its `timings` (policy_s, sim_s, reset_s) in episodes.jsonl, and each
training unit's `fit_s` / `demos_s` in trainings.jsonl (or RUN/artifacts/train-*/trained.json). A planned
unit takes the median of the closest measured units (same method and config, then the same method at
another config), and a timing measured at another config is scaled by the ratio of the method's
`cost_hints` (its FLOPs, from the sizes its config states): the policy's share of an episode and the
whole of a fit scale, the simulator's share does not. On GPUs a network's work takes its FLOPs at the
stated sustained rate (`--gpu-tflops`).
"""

from __future__ import annotations

import json
import math
import os
import statistics
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from harness.core.errors import ConfigError

DEFAULT_ROOTS = (Path("results"),)
FLOAT32_BYTES = 4


@dataclass(frozen=True)
class Cluster:
    nodes: int = 1
    cpus_per_node: int = field(default_factory=lambda: os.cpu_count() or 1)
    gpus_per_node: int = 0
    # What one GPU sustains on a method's network work, in TFLOP/s (an H100's dense bf16 is 989: 400 is about
    # 40 % of it). An assumption, printed with the estimate; benchmarks/paper_gpu_check.py measures a GPU.
    gpu_tflops: float = 400.0

    def __post_init__(self) -> None:
        for name in ("nodes", "cpus_per_node"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.gpus_per_node < 0:
            raise ConfigError(f"--gpus-per-node must be 0 or more, got {self.gpus_per_node}")
        if not self.gpu_tflops > 0:
            raise ConfigError(f"--gpu-tflops must be above 0, got {self.gpu_tflops}")

    def gpu_seconds(self, flops: float | None) -> float:
        return (flops or 0.0) / (self.gpu_tflops * 1e12)


@dataclass(frozen=True)
class Sample:
    """One measured unit."""

    method: str
    label: str
    config: object  # an episode's config_hash; a fit's config as sorted (key, value) items
    suite: str
    capability: str  # "policy" (an episode) | "world_model" (a 4D rollout scored) | "train" (a fit)
    task: str
    simulator: str
    seconds: float  # the whole unit (wall_s; a fit's fit_s)
    scalable_s: float  # the share that scales with the method's work (policy_s; the whole fit)
    hint: tuple | None  # the method's cost_hints (FLOPs, network calls) of the unit at that config, or None
    source: str


@dataclass
class Measured:
    evals: list[Sample] = field(default_factory=list)
    trains: list[Sample] = field(default_factory=list)
    demo_s: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))  # task -> seconds a demo
    record_bytes: list[float] = field(default_factory=list)  # bytes an episode record takes in episodes.jsonl
    runs: list[str] = field(default_factory=list)
    cpu_gflops: float = 30.0  # the float32 rate of the machine the timings were measured on (assumed: this one)


def _frozen(config: dict) -> tuple:
    return tuple(sorted((k, json.dumps(v, sort_keys=True)) for k, v in (config or {}).items()))


_HINTS: dict = {}


def hints(method: str, config: dict, image_size) -> dict:
    """The method's cost_hints at a config ({} where it declares none, or the config is not one it takes now)."""
    from harness.catalog import METHODS

    key = (method, _frozen(config), tuple(image_size))
    if key not in _HINTS:
        try:
            cls = METHODS.get(method)
            _HINTS[key] = dict(cls(cls.Config(**config)).cost_hints(tuple(image_size)))
        except Exception:  # an old run's config this code no longer takes: its timings stay unscaled
            _HINTS[key] = {}
    return _HINTS[key]


def _work(h: dict, kind: str) -> tuple | None:
    """(FLOPs, network calls) of a unit from cost_hints ("train" / "train_steps", "eval" / "eval_calls")."""
    if not h.get(kind):
        return None
    return float(h[kind]), float(h.get(f"{kind}_calls" if kind == "eval" else "train_steps") or 0.0)


def cpu_gflops(seconds: float = 0.5) -> float:
    """This machine's float32 matmul rate on one thread (units run one thread each), in GFLOP/s."""
    import time

    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        a, b = torch.randn(256, 256), torch.randn(256, 256)
        a @ b
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            a @ b
            n += 1
        return 2 * 256 ** 3 * n / (time.perf_counter() - t0) / 1e9
    finally:
        torch.set_num_threads(threads)


def _suite_image_size(manifest: dict) -> tuple[int, int]:
    import yaml

    try:
        raw = yaml.safe_load(manifest.get("suite_text") or "") or {}
        prof = (raw.get("profiles") or {}).get(manifest.get("profile")) or {}
        size = prof.get("image_size", raw.get("image_size", [128, 128]))
        return int(size[0]), int(size[1])
    except Exception:
        return 128, 128


def run_folders(roots) -> list[Path]:
    out = []
    for root in roots:
        root = Path(root)
        if not root.is_dir():
            raise ConfigError(f"--timings-from {root}: no such folder")
        for manifest in sorted(root.glob("**/manifest.json")):
            if (manifest.parent / "episodes.jsonl").is_file() and "cache" not in manifest.parts:
                out.append(manifest.parent)
    return out


def measure(roots=DEFAULT_ROOTS, gflops: float | None = None) -> Measured:
    """The timings stored under `roots`; `gflops`: the rate of the machine they were measured on (default:
    this machine's, measured now)."""
    from harness.store import read_jsonl

    m = Measured(cpu_gflops=gflops if gflops else cpu_gflops())
    for folder in run_folders(roots):
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
            rows = read_jsonl(folder / "episodes.jsonl")
        except Exception:  # a folder that is not a run of this harness's: not a source
            continue
        size = _suite_image_size(manifest)
        configs = {e.get("label"): e.get("config") or {} for e in manifest.get("methods", [])}
        m.runs.append(str(folder))
        if rows:
            m.record_bytes.append((folder / "episodes.jsonl").stat().st_size / len(rows))
        for r in rows:
            if r.get("failure") in ("worker_died", "sim_hang") or not isinstance(r.get("wall_s"), (int, float)):
                continue
            config = configs.get(r.get("label"), {})
            policy_s = float((r.get("timings") or {}).get("policy_s") or 0.0)
            m.evals.append(Sample(r["method"], r.get("label", ""), r.get("config_hash"), r.get("suite", ""), manifest.get("capability", "policy"),
                                  r.get("task", ""), r.get("simulator", ""),
                                  float(r["wall_s"]), min(policy_s, float(r["wall_s"])),
                                  _work(hints(r["method"], config, size), "eval"), str(folder)))
        for t in _trainings(folder):
            image = t.get("image_size") or size
            fit = float(t.get("fit_s") or 0.0)
            m.trains.append(Sample(t["method"], t.get("label", ""), _frozen(t.get("config") or {}),
                                   manifest.get("suite", ""), "train",
                                   t.get("task", ""), "", fit, fit,
                                   _work(hints(t["method"], t.get("config") or {}, image), "train"), str(folder)))
            demos_s = float(t.get("demos_s") or 0.0)
            seeds = t.get("train_seeds") or [0, 0]
            tasks = t.get("trained_on") or [t.get("task", "")]
            if demos_s > 1.0 and seeds[1]:
                for task in tasks:
                    m.demo_s[task].append(demos_s / (seeds[1] * len(tasks)))
    return m


def _trainings(folder: Path) -> list[dict]:
    """A run's training units with their seconds: trainings.jsonl (runs since issue 35), else trained.json."""
    from harness.store import read_jsonl

    logged = read_jsonl(folder / "trainings.jsonl") if (folder / "trainings.jsonl").is_file() else []
    with_seconds = [t for t in logged if "fit_s" in t]
    if with_seconds:
        return with_seconds
    out = []
    for f in sorted((folder / "artifacts").glob("train-*/trained.json")):
        try:
            out.append(json.loads(f.read_text()))
        except (OSError, ValueError):
            continue
    return out


@dataclass
class Line:
    """The estimate for one group of units of one method."""

    kind: str  # "train" | "eval" | "demos"
    method: str
    label: str
    units: int
    cpu_s: float
    gpu_s: float
    basis: str  # what the figure was made from


def _closest(samples: list[Sample], method: str, label: str, capability: str, config, suite: str, task: str,
             simulator: str) -> tuple[list[Sample], str]:
    """The measured units nearest the planned one: the same method and kind of unit always, then the same
    config, label (a suite's entry: the same at every profile), suite and task where there are such,
    widening one step at a time."""
    mine = [s for s in samples if s.method == method and s.capability == capability]
    tiers = (
        (lambda s: s.config == config and s.task == task and s.suite == suite, "measured: this config and task"),
        (lambda s: s.config == config and s.task == task, "measured: this config and task, another suite"),
        (lambda s: s.config == config and s.suite == suite, "measured: this config, other tasks"),
        (lambda s: s.label == label and s.suite == suite and s.task == task, "scaled from this entry's other profile"),
        (lambda s: s.label == label and s.suite == suite, "scaled from this entry's other profile, other tasks"),
        (lambda s: s.suite == suite and s.task == task, "scaled from another config"),
        (lambda s: s.task == task, "scaled from another config and suite"),
        (lambda s: s.suite == suite and s.simulator == simulator, "scaled from another config and task"),
        (lambda s: s.simulator == simulator, "scaled from another config, suite and task"),
        (lambda s: True, "scaled from another config, suite and simulator"),
    )
    for keep, basis in tiers:
        found = [s for s in mine if keep(s)]
        if found:
            return found, basis
    return [], "no measurement"


def _scaled(found: list[Sample], target: tuple | None, gflops: float) -> tuple[float, float]:
    """(median seconds of a unit, of which the method's network share) at the target's work. A measured
    network share is split into a cost per call (steps, sampling passes: what small nets on a CPU spend
    most of their time on) and its FLOPs at this machine's rate; the target pays its own calls and FLOPs.
    Without calls the share scales by the FLOP ratio alone."""
    fixed = statistics.median(s.seconds - s.scalable_s for s in found)
    rate = gflops * 1e9
    parts = []
    for s in found:
        if not (target and s.hint):
            parts.append(s.scalable_s)
            continue
        (f0, c0), (f1, c1) = s.hint, target
        if c0 > 0 and c1 > 0:
            per_call = max(0.0, s.scalable_s - f0 / rate) / c0
            parts.append(c1 * per_call + f1 / rate)
        else:
            parts.append(s.scalable_s * f1 / f0)
    scalable = statistics.median(parts)
    return fixed + scalable, scalable


@dataclass
class Estimate:
    suite: str
    profile: str
    lines: list[Line]
    cluster: Cluster
    disk: dict[str, float]
    wall_s: float
    longest_train_s: float
    assumptions: list[str]
    unmeasured: list[str]
    runs: list[str]

    @property
    def cpu_hours(self) -> float:
        return sum(x.cpu_s for x in self.lines) / 3600

    @property
    def gpu_hours(self) -> float:
        return sum(x.gpu_s for x in self.lines) / 3600

    def units(self, kind: str) -> int:
        return sum(x.units for x in self.lines if x.kind == kind)


def estimate(plan, measured: Measured, cluster: Cluster) -> Estimate:
    """The cost of `plan` (harness.runner.Plan) from `measured` on `cluster`."""
    from harness.catalog import METHODS
    from harness.training import demos_folder

    use_gpu = cluster.gpus_per_node > 0
    lines: list[Line] = []
    unmeasured: set[str] = set()
    groups: dict = defaultdict(list)
    for u in plan.units:
        groups[(u.method, u.label, u.config_hash, u.task, u.simulator, tuple(u.image_size))].append(u)
    by_label: dict = defaultdict(lambda: [0, 0.0, 0.0, set()])
    for (method, label, config_hash, task, simulator, size), units in groups.items():
        found, basis = _closest(measured.evals, method, label, plan.resolved.spec.capability, config_hash,
                                plan.resolved.spec.name, task, simulator)
        if not found:
            unmeasured.add(f"{label} ({method}) episodes: no stored run has one; counted at 0 s")
            continue
        target = _work(hints(method, units[0].config, size), "eval")
        unit_s, scalable = _scaled(found, target, measured.cpu_gflops)
        res = METHODS.get(method).resources
        gpu = use_gpu and res.gpus > 0 and target is not None
        # On a GPU the network's share is its FLOPs at the GPU's rate; the simulator's stays on the CPU,
        # which waits for the GPU meanwhile (one unit holds its CPU throughout).
        net_s = cluster.gpu_seconds(target[0]) if gpu else scalable
        acc = by_label[("eval", method, label)]
        acc[0] += len(units)
        acc[1] += len(units) * ((unit_s - scalable) + net_s) * res.cpus
        acc[2] += len(units) * net_s * res.gpus if gpu else 0.0
        acc[3].add(basis)
    longest = 0.0
    for t in plan.trainings:
        found, basis = _closest(measured.trains, t.method, t.label, "train", _frozen(t.config), plan.resolved.spec.name,
                                t.task, "")
        if not found:
            unmeasured.add(f"{t.label} ({t.method}) training: no stored run has one; counted at 0 s")
            continue
        target = _work(hints(t.method, t.config, t.image_size), "train")
        fit_s, _ = _scaled(found, target, measured.cpu_gflops)
        res = METHODS.get(t.method).resources
        gpu = use_gpu and res.train_gpus > 0 and target is not None
        seconds = cluster.gpu_seconds(target[0]) / res.train_gpus if gpu else fit_s
        longest = max(longest, seconds)
        acc = by_label[("train", t.method, t.label)]
        acc[0] += 1
        acc[1] += 0.0 if gpu else fit_s * res.train_cpus
        acc[2] += seconds * res.train_gpus if gpu else 0.0
        acc[3].add(basis)
    for (kind, method, label), (n, cpu, gpu, bases) in by_label.items():
        lines.append(Line(kind, method, label, n, cpu, gpu, "; ".join(sorted(bases))))
    # Demos: recorded once per (task, training seeds, image size), whichever unit asks first.
    demo_sets = {(task, v, t.train_seeds, tuple(t.image_size)) for t in plan.trainings for task, v in t.tasks}
    every = [x for xs in measured.demo_s.values() for x in xs]
    demo_cpu, n_demos, demo_bytes = 0.0, 0, 0.0
    for task, version, seeds, size in demo_sets:
        per = measured.demo_s.get(task) or every
        if not per:
            unmeasured.add(f"demos of {task}: no stored run recorded any; counted at 0 s")
            continue
        demo_cpu += statistics.median(per) * seeds[1]
        n_demos += seeds[1]
        demo_bytes += _demo_bytes(demos_folder(Path("results/cache"), task, version, seeds, size), size) * seeds[1]
    if demo_sets:
        lines.append(Line("demos", "-", "expert demos", n_demos, demo_cpu, 0.0,
                          f"{len(demo_sets)} demo sets, seconds a demo measured per task"))
    cpu_slots = cluster.nodes * cluster.cpus_per_node
    gpu_slots = cluster.nodes * cluster.gpus_per_node
    cpu_total = sum(x.cpu_s for x in lines)
    gpu_total = sum(x.gpu_s for x in lines)
    wall = max(cpu_total / cpu_slots, gpu_total / gpu_slots if gpu_slots else 0.0, longest)
    params = sum(hints(t.method, t.config, t.image_size).get("params", 0.0) for t in plan.trainings)
    record = statistics.median(measured.record_bytes) if measured.record_bytes else 2000.0
    disk = {"parts_bytes": params * FLOAT32_BYTES, "demos_bytes": demo_bytes, "episode_log_bytes": record * len(plan.units)}
    assumptions = [
        f"timings from {len(measured.runs)} stored run(s) ({len(measured.evals)} episodes, {len(measured.trains)} fits)",
        "a unit takes the median of the closest measured units: this config first, else the same method at another "
        "config, whose network share (policy_s of an episode; all of a fit) is split into a cost per network call "
        f"(training step, sampling pass) and its cost_hints FLOPs at {measured.cpu_gflops:.1f} GFLOP/s (this "
        "machine's one-thread float32 matmul rate, --cpu-gflops), then rebuilt at the planned config's calls and "
        "FLOPs; the simulator's share unscaled (image size included)",
        "each training unit's fit as measured in its run, parts it shares with others (demos, one world model) "
        "included as they were there; scaled by FLOPs, a part shared by several units (PointAction's variants' "
        "one world model) is counted in each of them: an upper bound",
        f"wall = max(CPU work / {cpu_slots} CPU slots, GPU work / {gpu_slots} GPUs, the longest training unit): "
        "perfect packing, no start-up or transfer",
        "parts on disk: float32 weights of every training unit's parameters (cost_hints['params'])",
    ]
    if use_gpu:
        assumptions.append(f"on a GPU a method's network work takes its cost_hints FLOPs at {cluster.gpu_tflops:g} "
                           "TFLOP/s sustained (--gpu-tflops; benchmarks/paper_gpu_check.py measures a GPU), one GPU a "
                           "fit (Resources.train_gpus), the simulator's share on the CPU")
    return Estimate(plan.resolved.spec.name, plan.resolved.profile, sorted(lines, key=lambda x: (x.kind, x.label)),
                    cluster, disk, wall, longest, assumptions, sorted(unmeasured), measured.runs)


def _demo_bytes(folder: Path, size) -> float:
    """Bytes a demo of this kind takes: measured from a demo folder in the cache where there is one."""
    parent = folder.parent
    sizes = []
    if parent.is_dir():
        for d in parent.glob(f"{folder.name.rsplit('-', 1)[0]}-*"):
            info = d / "meta" / "info.json"
            try:
                episodes = json.loads(info.read_text())["total_episodes"]
            except (OSError, ValueError, KeyError):
                continue
            total = sum(f.stat().st_size for f in d.rglob("*") if f.is_file())
            if episodes:
                sizes.append(total / episodes)
    return statistics.median(sizes) if sizes else 2e6 * (size[0] * size[1]) / (128 * 128)


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:,.1f} h" if seconds >= 360 else f"{seconds / 60:,.1f} min"


def _bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:,.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def format_estimate(e: Estimate) -> str:
    c = e.cluster
    out = [f"plan: suite {e.suite}, profile {e.profile}: {e.units('train')} training units, "
           f"{e.units('eval')} evaluation units",
           f"cluster: {c.nodes} node(s) x {c.cpus_per_node} CPUs x {c.gpus_per_node} GPUs", "",
           f"{'what':6s} {'label':34s} {'units':>7s} {'CPU-h':>10s} {'GPU-h':>9s}  basis"]
    for x in e.lines:
        out.append(f"{x.kind:6s} {x.label[:34]:34s} {x.units:7d} {x.cpu_s / 3600:10.2f} {x.gpu_s / 3600:9.2f}  {x.basis}")
    out += ["", f"total: {e.cpu_hours:,.2f} CPU-hours, {e.gpu_hours:,.2f} GPU-hours",
            f"wall time on this cluster: {_hours(e.wall_s)} (longest training unit {_hours(e.longest_train_s)})",
            f"disk: parts {_bytes(e.disk['parts_bytes'])}, demos {_bytes(e.disk['demos_bytes'])}, "
            f"episode logs {_bytes(e.disk['episode_log_bytes'])}", "", "assumptions:"]
    out += [f"  - {a}" for a in e.assumptions]
    if e.unmeasured:
        out += ["not measured (run a smaller profile of this suite first, e.g. --profile ci):"]
        out += [f"  - {u}" for u in e.unmeasured]
    return "\n".join(out)


def to_json(e: Estimate) -> dict:
    return {"suite": e.suite, "profile": e.profile, "training_units": e.units("train"),
            "evaluation_units": e.units("eval"), "cpu_hours": e.cpu_hours, "gpu_hours": e.gpu_hours,
            "wall_s": e.wall_s, "longest_train_s": e.longest_train_s, "disk": e.disk,
            "cluster": vars(e.cluster), "lines": [vars(x) for x in e.lines], "assumptions": e.assumptions,
            "unmeasured": e.unmeasured, "runs": e.runs, "finite": all(math.isfinite(v) for v in (e.cpu_hours, e.wall_s))}
