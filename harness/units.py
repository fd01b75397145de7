"""Expanding a resolved suite into evaluation units, each with an id that hashes everything that
determines its result (method + config, task + adapter version, regime, seed, image size)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from harness.core.errors import ConfigError
from harness.core.identity import config_dict, short_hash
from harness.suite import MethodEntry, ResolvedSuite


def build_config(method_cls: type, entry: MethodEntry, resolved: ResolvedSuite) -> Any:
    """The method's typed Config with the suite's overlay (and the profile's model size) applied."""
    cfg_cls = method_cls.Config
    fields = {f.name: f for f in dataclasses.fields(cfg_cls)} if dataclasses.is_dataclass(cfg_cls) else {}
    overlay = dict(entry.config)
    if resolved.model is not None and "model" in fields and "model" not in overlay:
        overlay["model"] = resolved.model
    if resolved.demos is not None and "demos" in fields and "demos" not in overlay:
        overlay["demos"] = resolved.demos  # a trained method's demo count is part of what it is
    if resolved.post_train_steps is not None and "post_train_steps" in fields and "post_train_steps" not in overlay:
        overlay["post_train_steps"] = resolved.post_train_steps  # the pretrained backbone's steps on the set
    unknown = sorted(set(overlay) - set(fields))
    if unknown:
        raise ConfigError(
            f"{resolved.spec.path}: method {entry.method!r} (label {entry.label!r}): unknown config "
            f"field(s) {unknown}; {cfg_cls.__name__} has: {sorted(fields) or 'no fields'}")
    for key, value in overlay.items():
        default = getattr(cfg_cls(), key)
        if default is not None and not _same_kind(default, value):
            raise ConfigError(
                f"{resolved.spec.path}: method {entry.method!r} config field {key!r}: expected "
                f"{type(default).__name__}, got {value!r}")
    try:
        return cfg_cls(**overlay)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{resolved.spec.path}: method {entry.method!r} (label {entry.label!r}): {e}") from None


def _same_kind(default: Any, value: Any) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, (int, float)):
        return isinstance(value, (int, float))
    if isinstance(default, (tuple, list)):
        return isinstance(value, (tuple, list))
    return isinstance(value, type(default))


@dataclass(frozen=True)
class EvalUnit:
    unit_id: str
    suite: str
    suite_version: int
    profile: str
    method: str
    label: str
    variant: str | None
    config: dict
    config_hash: str
    task: str
    task_version: int
    robot: str
    simulator: str
    regime: str
    seed: int
    episode: int  # index within the cell
    image_size: tuple[int, int]
    # A trained method's checkpoint folder (from its training unit). Not part of the id: the id
    # already hashes what determines the checkpoint (config, task, training seeds).
    checkpoint: str | None = None
    train_seeds: tuple[int, int] | None = None  # (first, count) of the demos it trained on
    method_version: int = 1
    identity: dict = dataclasses.field(default_factory=dict)  # Method.identity(), in the id when not empty
    metrics: tuple[str, ...] = ()  # per-episode metrics to compute (the suite's `metrics`); not in the id
    # What a trained method's training unit fits on (harness/protocol.py); its identity is in the id.
    train_set: Any = None  # harness.protocol.TrainingSet | None
    # What the unit evaluates: "policy" (an episode in the simulator) or "world_model" (a generated 4D
    # rollout scored against the recorded one, harness/gen4d.py). The suite's capability; in the id
    # when not "policy", so a gen4d unit never shares an id with an episode of the same method and seed.
    capability: str = "policy"
    # Where `--record` writes this unit's rerun recording (run_dir/artifacts/recordings); None: not recorded.
    # Not in the id: a recording shows an episode, it does not change it.
    record_dir: str | None = None
    # The `replay` regime: where the unit's recorded episode is (harness/replay.recording_source); else None.
    replay_source: dict | None = None
    # gen4d with an I3D (`--i3d` / HARNESS_I3D): {"model": the TorchScript file, "out": where the unit's
    # features go}; FVD is computed per cell from them (harness/gen4d.fvd_cells). Not in the id.
    i3d: dict | None = None
    # How it is run, not what it is (the suite's LIMIT_KEYS; not in the id): its wall-clock limit (None: none)
    # and how often a run that raised in the harness's own code is tried again.
    timeout_s: float | None = None
    retries: int = 0

    @property
    def train_key(self) -> str | None:
        """The training set among the plan's (the task itself under per-task training)."""
        return self.train_set.key if self.train_set is not None else None


def identity(method: str, config: dict, task: str, task_version: int, horizon: int, regime: str, seed: int,
             image_size: tuple[int, int], train_seeds: tuple[int, int] | None = None,
             method_version: int = 1, extra: dict | None = None, training: dict | None = None,
             capability: str = "policy") -> dict:
    # The suite name, profile and label are bookkeeping: they do not change an episode's outcome.
    ident = {"method": method, "config": config, "task": task, "task_version": task_version,
             "horizon": horizon, "regime": regime, "seed": seed, "image_size": list(image_size)}
    if train_seeds is not None:  # trained methods only, so the ids of untrained ones never change
        ident["train_seeds"] = list(train_seeds)
        ident["method_version"] = method_version
    if extra:  # Method.identity(): e.g. the training budget a size names (empty: ids as before it existed)
        ident["identity"] = extra
    if training:  # a shared training set or a corpus (TrainingSet.identity; None: per-task, ids as before)
        ident["training"] = training
    if capability != "policy":  # policy units' ids stay what they were before world-model units existed
        ident["capability"] = capability
    return ident


def task_regimes(tcls: type) -> tuple[str, ...]:
    """The regimes a task can be evaluated in: its own, and `replay` (offline, on recordings of its
    expert's held-out runs, harness/replay.py) where it has a scripted expert to record them."""
    from harness.replay import REPLAY

    return tuple(tcls.regimes) + ((REPLAY,) if tcls.expert is not None else ())


def expand(resolved: ResolvedSuite, methods: dict[str, type], tasks: dict[str, type],
           training: dict[str, Any] | None = None, replay_keys: dict[str, str] | None = None) -> list[EvalUnit]:
    """The suite's units; `training`: each task's TrainingSet (harness/protocol.py), for trained methods;
    `replay_keys`: the content key of each task's lab recordings (suite `replay_data`), in its replay ids."""
    from harness.replay import REPLAY

    units = []
    for entry in resolved.methods:
        config = build_config(methods[entry.method], entry, resolved)
        cfg = config_dict(config)
        extra = methods[entry.method](config).identity()
        chash = short_hash({"method": entry.method, "config": cfg, **({"identity": extra} if extra else {})})
        trained = methods[entry.method].needs_training
        train_seeds = (resolved.spec.seeds.train_start, resolved.demos or 0) if trained else None
        mversion = methods[entry.method].version
        for task_name in resolved.tasks:
            tcls = tasks[task_name]
            tset = (training or {}).get(task_name) if trained else None
            tident = tset.identity() if tset is not None else None
            privileged = methods[entry.method](config).uses_privileged()
            for regime in [r for r in resolved.regimes if r in task_regimes(tcls)]:
                if regime == REPLAY and privileged:
                    continue  # a recording has no simulator to give privileged access to
                lab = (replay_keys or {}).get(task_name) if regime == REPLAY else None
                for i, seed in enumerate(resolved.test_seeds()):
                    ident = identity(entry.method, cfg, task_name, tcls.version, tcls.horizon, regime,
                                     seed, resolved.image_size, train_seeds, mversion,
                                     {**extra, "replay_data": lab} if lab else extra, tident,
                                     resolved.spec.capability)
                    units.append(EvalUnit(
                        unit_id=short_hash(ident, 24), suite=resolved.spec.name,
                        suite_version=resolved.spec.version, profile=resolved.profile,
                        method=entry.method, label=entry.label, variant=entry.variant, config=cfg,
                        config_hash=chash,
                        task=task_name, task_version=tcls.version, robot=tcls.robot,
                        simulator=tcls.simulator, regime=regime, seed=seed, episode=i,
                        image_size=resolved.image_size, train_seeds=train_seeds, method_version=mversion,
                        identity=extra, metrics=resolved.metrics, train_set=tset,
                        capability=resolved.spec.capability, timeout_s=resolved.episode_timeout_s,
                        retries=resolved.retries))
    ids = [u.unit_id for u in units]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{resolved.spec.path}: two method entries have the same method and config, "
                          "so their units would be identical; give them different configs or drop one")
    return units
