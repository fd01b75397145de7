"""Suite files: versioned YAML that names methods (with config overlays), tasks, regimes, episodes,
seeds and profiles. Loading validates every field and names the file and field on any error."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from harness.core.api import CAPABILITIES
from harness.core.errors import ConfigError, abridged
from harness.episode_metrics import EPISODE_METRICS
from harness.paths import data_path

PROFILES = ("ci", "demo", "small", "paper")  # demo: `make demo`, a ci-sized look at a suite
# The training scope (docs/protocol.md): what each stage trains on. `train_on` "per-task" (each task
# on its own demos) or task names / groups (one fit on all of them, evaluated on every task); `pretrain`
# a corpus (harness/corpora/*.yaml, or a path to one) the 4D backbone is pretrained on first.
SCOPE_KEYS = {"train_on", "pretrain", "corpus_clips", "post_train_steps"}
# How a unit is run, not what it is (never in a unit's id): `episode_timeout_s`, a unit's wall-clock limit
# (past it the episode fails with `sim_hang`); `retries`, how often a unit whose run raised in the
# harness's own code is tried again before it is left pending (harness/executors.py).
LIMIT_KEYS = {"episode_timeout_s", "retries"}
TOP_KEYS = {"name", "version", "description", "capability", "tasks", "regimes", "methods", "episodes",
            "seeds", "profiles", "default_profile", "image_size", "metrics", "replay_data"} | SCOPE_KEYS | LIMIT_KEYS
PROFILE_KEYS = {"tasks", "regimes", "episodes", "demos", "model", "image_size", "replay_data"} | SCOPE_KEYS | LIMIT_KEYS
PER_TASK = "per-task"
METHOD_KEYS = {"method", "label", "config", "variant"}
SEED_KEYS = {"train_start", "test_start"}


@dataclass(frozen=True)
class MethodEntry:
    method: str
    label: str
    config: dict[str, Any] = field(default_factory=dict)
    variant: str | None = None  # a named configuration (e.g. an ablation row); tables key on it


@dataclass(frozen=True)
class Seeds:
    train_start: int = 0
    test_start: int = 100_000


@dataclass(frozen=True)
class SuiteSpec:
    name: str
    version: int
    path: Path
    sha256: str  # of the file's bytes: a run folder belongs to one exact suite file
    capability: str
    description: str
    tasks: tuple[str, ...]
    regimes: tuple[str, ...]
    methods: tuple[MethodEntry, ...]
    episodes: int
    seeds: Seeds
    image_size: tuple[int, int]
    profiles: dict[str, dict[str, Any]]
    default_profile: str
    metrics: tuple[str, ...] = ()  # per-episode metrics the harness computes (harness/episode_metrics.py)
    scope: dict[str, Any] = field(default_factory=dict)  # the top level's SCOPE_KEYS, as written
    limits: dict[str, Any] = field(default_factory=dict)  # the top level's LIMIT_KEYS, as written


@dataclass(frozen=True)
class ResolvedSuite:
    """A suite at one profile: what the runner expands into units."""

    spec: SuiteSpec
    profile: str
    tasks: tuple[str, ...]
    regimes: tuple[str, ...]
    methods: tuple[MethodEntry, ...]
    episodes: int
    demos: int | None
    model: str | None
    image_size: tuple[int, int]
    # The training scope: None trains each task on its own demos; else the names (tasks or groups,
    # expanded by the runner) of the one training set every task is evaluated from.
    train_on: tuple[str, ...] | None = None
    pretrain: str | None = None  # a corpus name (corpus/...) or a corpus YAML path; None: no pretraining
    corpus_clips: int | None = None  # clips per corpus source (None: the corpus file's own `clips`)
    post_train_steps: int | None = None  # the pretrained backbone's steps on the training set
    # The `replay` regime's recordings of a task where they are not the harness's own (harness/replay.py):
    # task -> a LeRobot v3 folder (relative paths: from the suite file's folder).
    replay_data: dict[str, str] = field(default_factory=dict)
    episode_timeout_s: float | None = None  # a unit's wall-clock limit (None: none)
    retries: int = 0  # tries again of a unit whose run raised in the harness's own code

    @property
    def metrics(self) -> tuple[str, ...]:
        return self.spec.metrics

    def test_seeds(self) -> list[int]:
        return [self.spec.seeds.test_start + i for i in range(self.episodes)]

    def train_seeds(self) -> list[int]:
        return [self.spec.seeds.train_start + i for i in range(self.demos or 0)]


class _Checker:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, expected: str, got: Any) -> ConfigError:
        return ConfigError(f"{self.path}: field '{where}': expected {expected}, got {abridged(got)}")

    def keys(self, where: str, obj: dict, allowed: set[str]) -> None:
        # YAML allows keys of any type ("? [1]", "1: x"): name them before sorting, which needs strings
        odd = [k for k in obj if not isinstance(k, str)]
        if odd:
            raise ConfigError(f"{self.path}: field name(s) in {where or 'the top level'} must be strings, got "
                              f"{', '.join(repr(k) for k in odd[:5])}; allowed: {', '.join(sorted(allowed))}")
        extra = sorted(set(obj) - allowed)
        if extra:
            import difflib

            hints = [difflib.get_close_matches(k, sorted(allowed), n=1) for k in extra]
            said = ", ".join(f"{k!r}" + (f" (did you mean {h[0]!r}?)" if h else "") for k, h in zip(extra, hints))
            raise ConfigError(f"{self.path}: unknown field(s) in {where or 'the top level'}: {said}; "
                              f"allowed: {', '.join(sorted(allowed))}")

    def mapping(self, where: str, obj: Any) -> dict:
        if not isinstance(obj, dict):
            raise self.fail(where, "a mapping", obj)
        return obj

    def pos_int(self, where: str, obj: Any) -> int:
        if isinstance(obj, bool) or not isinstance(obj, int) or obj <= 0:
            raise self.fail(where, "a positive integer", obj)
        return obj

    def nonneg_int(self, where: str, obj: Any) -> int:
        if isinstance(obj, bool) or not isinstance(obj, int) or obj < 0:
            raise self.fail(where, "a non-negative integer", obj)
        return obj

    def str_list(self, where: str, obj: Any) -> tuple[str, ...]:
        if not isinstance(obj, list) or not obj or not all(isinstance(x, str) and x for x in obj):
            raise self.fail(where, "a non-empty list of names", obj)
        if len(set(obj)) != len(obj):
            raise self.fail(where, "names without repeats", obj)
        return tuple(obj)

    def pos_number(self, where: str, obj: Any) -> float:
        if isinstance(obj, bool) or not isinstance(obj, (int, float)) or not obj > 0 or obj == float("inf"):
            raise self.fail(where, "a positive number of seconds", obj)
        return float(obj)

    def image_size(self, where: str, obj: Any) -> tuple[int, int]:
        if (not isinstance(obj, list) or len(obj) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in obj)):
            raise self.fail(where, "[height, width] in pixels", obj)
        return (obj[0], obj[1])


def load_suite(path: Path) -> SuiteSpec:
    path = Path(path)
    try:
        raw_bytes = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the suite file ({e.strerror or e}); give the path of a suite YAML "
                          "or a built-in suite's name") from None
    try:
        raw = yaml.safe_load(raw_bytes)
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    except RecursionError:  # PyYAML's parser recurses once per nesting level
        raise ConfigError(f"{path}: nested too deeply to be a suite file (hundreds of levels of [ or {{)") from None
    c = _Checker(path)
    raw = c.mapping("", raw)
    c.keys("", raw, TOP_KEYS)
    for key in ("name", "version", "tasks", "methods"):
        if key not in raw:
            raise ConfigError(f"{path}: missing required field '{key}'")
    name = raw["name"]
    if not isinstance(name, str) or not name:
        raise c.fail("name", "a non-empty string", name)
    version = c.pos_int("version", raw["version"])
    capability = raw.get("capability", "policy")
    if not isinstance(capability, str) or capability not in CAPABILITIES:
        raise c.fail("capability", f"one of {sorted(CAPABILITIES)}", capability)

    methods_raw = raw["methods"]
    if not isinstance(methods_raw, list) or not methods_raw:
        raise c.fail("methods", "a non-empty list of {method, label, config} entries", methods_raw)
    methods = []
    for i, m in enumerate(methods_raw):
        where = f"methods[{i}]"
        if isinstance(m, str):
            m = {"method": m}
        m = c.mapping(where, m)
        c.keys(where, m, METHOD_KEYS)
        if not isinstance(m.get("method"), str) or not m["method"]:
            raise c.fail(f"{where}.method", "the name of a registered method", m.get("method"))
        label = m.get("label", m["method"])
        if not isinstance(label, str) or not label:
            raise c.fail(f"{where}.label", "a non-empty string", label)
        cfg = m.get("config") or {}
        c.mapping(f"{where}.config", cfg)
        variant = m.get("variant")
        if variant is not None and (not isinstance(variant, str) or not variant):
            raise c.fail(f"{where}.variant", "a non-empty string", variant)
        methods.append(MethodEntry(m["method"], label, dict(cfg), variant))
    labels = [m.label for m in methods]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise c.fail("methods", "a distinct label per entry", dup)

    seeds_raw = c.mapping("seeds", raw.get("seeds", {}))
    c.keys("seeds", seeds_raw, SEED_KEYS)
    seeds = Seeds(**{k: c.nonneg_int(f"seeds.{k}", v) for k, v in seeds_raw.items()})

    profiles = {}
    for pname, prof in c.mapping("profiles", raw.get("profiles", {})).items():
        if pname not in PROFILES:
            raise c.fail(f"profiles.{pname}", f"a profile name among {list(PROFILES)}", pname)
        prof = c.mapping(f"profiles.{pname}", prof or {})
        c.keys(f"profiles.{pname}", prof, PROFILE_KEYS)
        profiles[pname] = prof
    default_profile = raw.get("default_profile", "small" if "small" in profiles else next(iter(profiles), "small"))
    if profiles and (not isinstance(default_profile, str) or default_profile not in profiles):
        raise c.fail("default_profile", f"one of the suite's profiles {sorted(profiles)}", default_profile)

    metrics = c.str_list("metrics", raw["metrics"]) if "metrics" in raw else ()
    unknown = [m for m in metrics if m not in EPISODE_METRICS]
    if unknown:
        raise c.fail("metrics", f"episode metrics among {sorted(EPISODE_METRICS)}", unknown)

    scope = {k: raw[k] for k in SCOPE_KEYS | {"replay_data"} if k in raw}
    spec = SuiteSpec(
        name=name, version=version, path=path.resolve(), sha256=hashlib.sha256(raw_bytes).hexdigest(),
        capability=capability, description=str(raw.get("description", "")).strip(),
        tasks=c.str_list("tasks", raw["tasks"]),
        regimes=c.str_list("regimes", raw.get("regimes", ["id"])),
        methods=tuple(methods), episodes=c.pos_int("episodes", raw.get("episodes", 10)), seeds=seeds,
        image_size=c.image_size("image_size", raw.get("image_size", [128, 128])),
        profiles=profiles, default_profile=default_profile, metrics=metrics, scope=scope,
        limits={k: raw[k] for k in LIMIT_KEYS if k in raw})
    for pname in profiles or [None]:  # fail on a bad profile (or scope) now, not when someone first runs it
        resolve(spec, pname)
    return spec


def resolve(spec: SuiteSpec, profile: str | None) -> ResolvedSuite:
    profile = profile or spec.default_profile
    if spec.profiles and profile not in spec.profiles:
        import difflib

        near = difflib.get_close_matches(profile, sorted(spec.profiles), n=1)
        raise ConfigError(f"suite {spec.name!r} has no profile {profile!r}"
                          + (f"; did you mean {near[0]!r}?" if near else "")
                          + f" (profiles: {', '.join(sorted(spec.profiles))})")
    prof = spec.profiles.get(profile, {})
    c = _Checker(spec.path)
    where = f"profiles.{profile}"
    demos = prof.get("demos")
    resolved = ResolvedSuite(
        spec=spec, profile=profile,
        tasks=c.str_list(f"{where}.tasks", prof["tasks"]) if "tasks" in prof else spec.tasks,
        regimes=c.str_list(f"{where}.regimes", prof["regimes"]) if "regimes" in prof else spec.regimes,
        methods=spec.methods,
        episodes=c.pos_int(f"{where}.episodes", prof["episodes"]) if "episodes" in prof else spec.episodes,
        demos=c.pos_int(f"{where}.demos", demos) if demos is not None else None,
        model=prof.get("model"),
        image_size=c.image_size(f"{where}.image_size", prof["image_size"]) if "image_size" in prof
        else spec.image_size,
        replay_data=_replay_data(c, spec, prof, where),
        **_limits(c, spec, prof, where), **_scope(c, spec, prof, where))
    s = spec.seeds
    train = range(s.train_start, s.train_start + (resolved.demos or 0))
    test = range(s.test_start, s.test_start + resolved.episodes)
    if train and test and train.start < test.stop and test.start < train.stop:
        raise ConfigError(f"{spec.path}: profile {profile!r}: train seeds {train.start}..{train.stop - 1} "
                          f"overlap test seeds {test.start}..{test.stop - 1}; move seeds.test_start")
    return resolved


def _limits(c: _Checker, spec: SuiteSpec, prof: dict, where: str) -> dict[str, Any]:
    """`episode_timeout_s` and `retries`, the profile's over the top level's."""
    out = {}
    for key, check in (("episode_timeout_s", c.pos_number), ("retries", c.nonneg_int)):
        if key in prof:
            out[key] = check(f"{where}.{key}", prof[key])
        elif key in spec.limits:
            out[key] = check(key, spec.limits[key])
    return out


def _replay_data(c: _Checker, spec: SuiteSpec, prof: dict, where: str) -> dict[str, str]:
    """`replay_data` (the profile's over the top level's): task -> an existing LeRobot v3 folder."""
    key = f"{where}.replay_data" if "replay_data" in prof else "replay_data"
    raw = prof.get("replay_data", spec.scope.get("replay_data", {}))
    raw = c.mapping(key, raw if raw is not None else {})
    out = {}
    for task, folder in raw.items():
        if not isinstance(folder, str) or not folder:
            raise c.fail(f"{key}.{task}", "the path of a LeRobot v3 folder", folder)
        path = data_path(folder, spec.path.parent, spec.path, f"{key}.{task}")
        if not (path / "meta" / "info.json").is_file():
            raise ConfigError(f"{spec.path}: field '{key}.{task}': {path} is not a LeRobot v3 folder (no "
                              "meta/info.json); record one with `harness demos` or convert a lab's recordings")
        out[str(task)] = str(path.resolve())
    return out


def _scope(c: _Checker, spec: SuiteSpec, prof: dict, where: str) -> dict:
    """The profile's training scope over the suite's: each key the profile gives replaces the top level's."""
    merged = {**spec.scope, **{k: v for k, v in prof.items() if k in SCOPE_KEYS}}

    def at(key: str) -> str:
        return f"{where}.{key}" if key in prof else key

    out: dict[str, Any] = {}
    train_on = merged.get("train_on", PER_TASK)
    if train_on != PER_TASK:
        out["train_on"] = c.str_list(at("train_on"), [train_on] if isinstance(train_on, str) else train_on)
    pretrain = merged.get("pretrain")
    if pretrain is not None:
        if not isinstance(pretrain, str) or not pretrain:
            raise c.fail(at("pretrain"), "a corpus name (e.g. corpus/sim-pretrain) or a corpus YAML path", pretrain)
        if Path(pretrain).suffix in (".yaml", ".yml"):  # a path (as given: read from the working folder)
            data_path(pretrain, Path.cwd(), spec.path, at("pretrain"))
        out["pretrain"] = pretrain
    for key in ("corpus_clips", "post_train_steps"):
        if key in merged:
            out[key] = (c.pos_int if key == "corpus_clips" else c.nonneg_int)(at(key), merged[key])
    if ("corpus_clips" in out or "post_train_steps" in out) and "pretrain" not in out:
        key = "corpus_clips" if "corpus_clips" in out else "post_train_steps"
        raise ConfigError(f"{spec.path}: field '{at(key)}' needs a pretraining corpus: set `pretrain`")
    return out
