"""The training protocol of a suite (docs/protocol.md): what each training unit fits on, checked before any
simulator starts.

- `train_on: per-task` (the default): each evaluated task trains on its own demos;
- `train_on: [names]` (tasks or groups, e.g. sim15/seen): one training set; a method fits once on all of
  its tasks' demos, each conditioned on its task's instruction, and is evaluated on every task of the
  suite, unseen ones zero-shot;
- `pretrain: corpus/...`: a corpus of other tasks' video that a method's backbone is pretrained on first.

Refused: a training set or a corpus that holds a task evaluated under `ood-task` (on any arm), per-task
training of such a task, a corpus that holds any evaluated task, and a scope that names nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.core.errors import ConfigError
from harness.core.identity import short_hash
from harness.corpus import CorpusSpec, base_task, corpus_path, load_corpus
from harness.suite import ResolvedSuite

OOD_TASK = "ood-task"


@dataclass(frozen=True)
class CorpusRef:
    """A suite's pretraining corpus at its profile: the file, the clips per source, and the content key."""

    path: str
    clips: int | None
    key: str


@dataclass(frozen=True)
class TrainingSet:
    """What one training unit fits on: the tasks whose demos it reads, and the corpus it pretrains on."""

    name: str  # the task (per-task) or the scope as the suite wrote it (e.g. "sim15/seen")
    tasks: tuple[tuple[str, int], ...]  # (task, version), in order
    per_task: bool
    corpus: CorpusRef | None = None

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(t for t, _ in self.tasks)

    def identity(self) -> dict | None:
        """What enters the ids of the units trained on it; None for per-task training without a corpus,
        whose ids stay what they were before scopes existed."""
        if self.per_task and self.corpus is None:
            return None
        return {"train_on": "per-task" if self.per_task else [list(t) for t in self.tasks],
                "corpus": self.corpus.key if self.corpus else None}

    @property
    def key(self) -> str:
        """Names the training set among a plan's: the task itself for per-task training."""
        ident = self.identity()
        return self.name if ident is None else f"{self.name}-{short_hash(ident, 10)}"


def ood_task_evaluated(resolved: ResolvedSuite, task_classes: dict[str, type]) -> list[str]:
    """The suite's tasks that it evaluates under ood-task (unseen: zero-shot)."""
    if OOD_TASK not in resolved.regimes:
        return []
    return [t for t, cls in task_classes.items() if OOD_TASK in cls.regimes]


def plan_training(resolved: ResolvedSuite, task_classes: dict[str, type], trains: bool,
                  expand_groups, task_registry, cache_dir: Path) -> dict[str, TrainingSet]:
    """Each evaluated task's training set (the same object for all under a shared scope), after the
    checks above. `trains`: whether any method of the suite learns (a scope is still checked if not)."""
    where = f"{resolved.spec.path} (profile {resolved.profile!r})"
    unseen = ood_task_evaluated(resolved, task_classes)
    unseen_bases = {base_task(t): t for t in unseen}
    corpus = _corpus(resolved, task_classes, task_registry, cache_dir, where)
    if resolved.train_on is None:
        if trains and unseen:
            raise ConfigError(f"{where}: field 'train_on' is per-task, so a trained method would fit on the demos "
                              f"of {unseen}, which the suite evaluates under ood-task (zero-shot); set train_on to "
                              "the seen tasks (e.g. sim15/seen)")
        return {t: TrainingSet(t, ((t, cls.version),), per_task=True, corpus=corpus)
                for t, cls in task_classes.items()}
    names = expand_groups(resolved.train_on)
    if not names:
        raise ConfigError(f"{where}: field 'train_on' {list(resolved.train_on)} names no task")
    classes = {n: task_registry.get(n) for n in names}  # an unknown name fails here, with a suggestion
    leaks = sorted(f"{n} (is {unseen_bases[base_task(n)]})" if base_task(n) != n else n
                   for n in names if base_task(n) in unseen_bases)
    if leaks:
        raise ConfigError(f"{where}: field 'train_on' holds {leaks}, which the suite evaluates under ood-task; "
                          "an unseen task's demos may reach no fit: take it out of train_on")
    if trains:
        no_expert = [n for n, c in classes.items() if c.expert is None]
        if no_expert:
            raise ConfigError(f"{where}: field 'train_on': {no_expert} have no scripted expert to record demos from")
    shared = TrainingSet(", ".join(resolved.train_on), tuple((n, c.version) for n, c in classes.items()),
                         per_task=False, corpus=corpus)
    return {t: shared for t in task_classes}


def _corpus(resolved: ResolvedSuite, task_classes: dict[str, type], task_registry, cache_dir: Path,
            where: str) -> CorpusRef | None:
    if resolved.pretrain is None:
        return None
    from harness.corpus import RecordedCorpus

    spec: CorpusSpec = load_corpus(corpus_path(resolved.pretrain))
    for t in spec.task_names():
        task_registry.get(t)  # an unknown source task fails now, with a suggestion
    evaluated = {base_task(t): t for t in task_classes}
    named = sorted(t for t in spec.task_names() + _lerobot_tasks(spec) if base_task(t) in evaluated)
    if named:
        raise ConfigError(f"{where}: field 'pretrain': corpus {spec.name} ({spec.path}) holds {named}, which the "
                          "suite evaluates; a pretraining corpus is of other tasks: drop them from its sources")
    corpus = RecordedCorpus(spec, cache_dir, resolved.image_size, resolved.corpus_clips)
    return CorpusRef(str(spec.path), resolved.corpus_clips, corpus.key)


def _lerobot_tasks(spec: CorpusSpec) -> list[str]:
    """The harness tasks LeRobot sources say they were recorded from (`harness demos` writes it)."""
    import json

    out = []
    for s in spec.sources:
        if s.lerobot is not None:
            info = json.loads((s.lerobot / "meta" / "info.json").read_text())
            task = info.get("pointaction", {}).get("task")
            if task:
                out.append(task)
    return out
