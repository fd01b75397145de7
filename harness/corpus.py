"""Pretraining corpora (a suite's `pretrain:`): RGB + XYZ video of tasks and arms other than the evaluated
ones, in the roles of DROID and BridgeData V2. No actions are needed, and a failed expert run is as
good a video as a successful one.

A corpus file (harness/corpora/<name>.yaml, registered as corpus/<name>, or any YAML path):

    name: sim-pretrain
    version: 1
    clips: 8                 # clips per source; a suite profile's `corpus_clips` overrides it
    seed_start: 500000       # the seeds sources are recorded from
    sources:
      - {task: maniskill/PlaceSphere}          # a registered task, recorded with its scripted expert
      - {lerobot: /data/my_lab_recordings}     # a LeRobot v3 folder with depth and cameras

Task sources are recorded into the cache, one file per seed, each written whole or not at all:

    CACHE/corpus/<task>-<hash>/seed_<s>.npz     rgb, depth (lossless), camera, instruction, success
    CACHE/corpus/<task>-<hash>/seed_<s>.failed  the expert's plan failed there: no video, not retried

so a larger profile adds clips to a smaller one's, and an interrupted recording resumes.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from harness.core.api import PAPER_FRAMES, STEPS_PER_CHUNK_STEP, CameraSpec, VideoCorpus
from harness.core.errors import ConfigError, HarnessError
from harness.core.geometry import depth_to_xyz
from harness.core.identity import short_hash
from harness.paths import data_path
from harness.parts import CACHE_VERSION

TOP_KEYS = {"name", "version", "description", "clips", "seed_start", "sources"}
SOURCE_KEYS = {"task", "lerobot", "clips"}


@dataclass(frozen=True)
class CorpusSource:
    task: str | None = None  # a registered task name (its scripted expert records it)
    lerobot: Path | None = None  # a LeRobot v3 dataset folder with this harness's geometry extras
    clips: int | None = None  # this source's clip count, over the corpus's

    @property
    def label(self) -> str:
        return self.task or str(self.lerobot)


@dataclass(frozen=True)
class CorpusSpec:
    name: str
    version: int
    path: Path
    sources: tuple[CorpusSource, ...]
    clips: int
    seed_start: int = 500_000
    description: str = ""

    def task_names(self) -> list[str]:
        return [s.task for s in self.sources if s.task]


def load_corpus(path: Path) -> CorpusSpec:
    """A corpus file, every field checked; errors name the file and the field."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{path}: cannot read the corpus file: {e}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: a corpus file is a mapping with name, version, clips and sources")
    extra = sorted(set(raw) - TOP_KEYS)
    if extra:
        raise ConfigError(f"{path}: unknown corpus field(s) {extra}; allowed: {sorted(TOP_KEYS)}")
    for key in ("name", "version", "sources"):
        if key not in raw:
            raise ConfigError(f"{path}: missing required field '{key}'")

    def pos_int(where: str, v: Any) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise ConfigError(f"{path}: field '{where}': expected a positive integer, got {v!r}")
        return v

    if not isinstance(raw["sources"], list) or not raw["sources"]:
        raise ConfigError(f"{path}: field 'sources': expected a non-empty list of {{task: ...}} or "
                          f"{{lerobot: ...}} entries, got {raw['sources']!r}")
    sources = []
    for i, s in enumerate(raw["sources"]):
        where = f"sources[{i}]"
        if not isinstance(s, dict) or set(s) - SOURCE_KEYS or len({"task", "lerobot"} & set(s)) != 1:
            raise ConfigError(f"{path}: field '{where}': expected exactly one of task: NAME or lerobot: FOLDER "
                              f"(and optionally clips: N), got {s!r}")
        clips = pos_int(f"{where}.clips", s["clips"]) if "clips" in s else None
        if "task" in s:
            if not isinstance(s["task"], str) or not s["task"]:
                raise ConfigError(f"{path}: field '{where}.task': expected a registered task name, got {s['task']!r}")
            sources.append(CorpusSource(task=s["task"], clips=clips))
        else:
            folder = data_path(os.path.expanduser(str(s["lerobot"])), path.parent, path, f"{where}.lerobot")
            if not (folder / "meta" / "info.json").is_file():
                raise ConfigError(f"{path}: field '{where}.lerobot': {folder} has no meta/info.json; give a "
                                  "LeRobot v3 dataset folder")
            sources.append(CorpusSource(lerobot=folder.resolve(), clips=clips))
    labels = [s.label for s in sources]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{path}: field 'sources': a source is named twice: {labels}")
    return CorpusSpec(name=str(raw["name"]), version=pos_int("version", raw["version"]), path=path.resolve(),
                      sources=tuple(sources), clips=pos_int("clips", raw.get("clips", 8)),
                      seed_start=int(raw.get("seed_start", 500_000)),
                      description=str(raw.get("description", "")).strip())


def corpus_path(name: str) -> Path:
    """A suite's `pretrain:` value -> the corpus file: a registered corpus/<name>, or a YAML path."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_file():
            raise ConfigError(f"pretrain: corpus file {p} does not exist")
        return p
    from harness.catalog import CORPORA

    return Path(CORPORA.get(name))


def base_task(name: str) -> str:
    """A task's scene and goal without its arm: robosuite/Lift@sawyer -> robosuite/Lift. A corpus may not
    hold an evaluated task on another arm either: that is the same task's video."""
    return name.split("@", 1)[0]


def source_seeds(spec: CorpusSpec, source: CorpusSource, clips: int | None) -> int:
    return source.clips or clips or spec.clips


class RecordedCorpus(VideoCorpus):
    """A corpus spec at a clip count, image size and chunk time base: its clips recorded on first need."""

    def __init__(self, spec: CorpusSpec, cache_dir: Path, image_size: tuple[int, int], clips: int | None = None,
                 log=print) -> None:
        self.spec, self.cache_dir, self.image_size, self.n, self.log = spec, Path(cache_dir), tuple(image_size), clips, log

    @property
    def name(self) -> str:
        return self.spec.name

    def identity(self, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> dict:
        """What the clips are made of: every source with its task version (or dataset fingerprint) and seeds."""
        from harness.catalog import TASKS

        srcs = []
        for s in self.spec.sources:
            n = source_seeds(self.spec, s, self.n)
            if s.task:
                srcs.append({"task": s.task, "version": TASKS.get(s.task).version, "clips": n})
            else:
                srcs.append({"lerobot": str(s.lerobot), "clips": n, "files": _fingerprint(s.lerobot)})
        return {"corpus": self.spec.name, "version": self.spec.version, "sources": srcs,
                "seed_start": self.spec.seed_start, "image_size": list(self.image_size), "frames": frames,
                "stride": stride, "cache": CACHE_VERSION}

    @property
    def key(self) -> str:
        return f"{self.spec.name}-{short_hash(self.identity(), 12)}"

    def clips(self, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> list[dict]:
        out = []
        for s in self.spec.sources:
            n = source_seeds(self.spec, s, self.n)
            got = (self._task_clips(s.task, n, frames, stride) if s.task
                   else _lerobot_clips(s.lerobot, n, frames, stride))
            out.extend(got)
        if not out:
            raise HarnessError(f"corpus {self.spec.name} ({self.spec.path}): no source gave a clip")
        return out

    # -- task sources ----------------------------------------------------------------------
    def source_folder(self, task: str, frames: int, stride: int) -> Path:
        from harness.catalog import TASKS

        key = short_hash({"task": task, "version": TASKS.get(task).version, "image_size": list(self.image_size),
                          "frames": frames, "stride": stride, "cache": CACHE_VERSION}, 12)
        return self.cache_dir / "corpus" / f"{task.replace('/', '-')}-{key}"

    def _task_clips(self, task: str, n: int, frames: int, stride: int) -> list[dict]:
        """The first n seeds' clips of a task source (from seed_start on); records those missing. A seed
        whose plan failed is passed over, up to 2 n seeds."""
        from harness.parts import _exclusive, lock_file

        folder = self.source_folder(task, frames, stride)
        folder.mkdir(parents=True, exist_ok=True)
        with _exclusive(lock_file(folder)):  # one recorder per source at a time; the others then read
            clips, seed, recorder = [], self.spec.seed_start, None
            try:
                while len(clips) < n and seed < self.spec.seed_start + 2 * n:
                    f = folder / f"seed_{seed}.npz"
                    if not f.is_file() and not (folder / f"seed_{seed}.failed").is_file():
                        recorder = recorder or _Recorder(task, self.image_size)
                        recorder.record(seed, f, frames, stride, self.log)
                    if f.is_file():
                        clips.append(_read_clip(f))
                    seed += 1
            finally:
                if recorder is not None:
                    recorder.close()
        if len(clips) < n:
            self.log(f"[corpus {self.spec.name}] {task}: {len(clips)} of {n} clips (plans failed on the other seeds)")
        return clips


class _Recorder:
    """A rendered task whose expert is recorded for its first chunk, from one seed at a time."""

    def __init__(self, task: str, image_size: tuple[int, int]) -> None:
        from harness.catalog import TASKS
        from tasks.base import TaskOptions

        cls = TASKS.get(task)
        if cls.expert is None:
            raise ConfigError(f"corpus source {task!r} has no scripted expert to record; use a task with one "
                              "or a lerobot: source")
        self.name = task
        self.task = cls(TaskOptions(render=True, image_size=tuple(image_size), regime=cls.regimes[0]))

    def record(self, seed: int, out: Path, frames: int, stride: int, log) -> None:
        from tasks.chunks import chunk_indices, expert_rollout

        need = (frames - 1) * stride + 1  # observations up to the chunk's last frame
        seen, run = [], expert_rollout(self.task, seed)
        try:
            for step in run:
                seen.append(step.obs)
                if len(seen) >= need:
                    break
        except Exception as e:  # a failed plan: no video from this seed (the marker says why)
            out.with_suffix(".failed").write_text(json.dumps({"seed": seed, "error": repr(e)[:500]}))
            log(f"[corpus] {self.name} seed {seed}: no clip ({e!r:.200})")
            return
        fi, _ = chunk_indices(len(seen), frames, stride)
        picked = [seen[i] for i in fi]
        cam = picked[0].camera
        tmp = out.with_name(out.name + ".partial.npz")
        np.savez_compressed(tmp, rgb=np.stack([o.rgb for o in picked]), depth=np.stack([o.depth for o in picked]),
                            intrinsics=cam.intrinsics, cam2world=cam.cam2world, success=run.success, seed=seed,
                            instruction=self.task.spec.instruction, source=self.name)
        tmp.rename(out)  # whole or not at all

    def close(self) -> None:
        self.task.close()


def _read_clip(path: Path) -> dict:
    with np.load(path) as z:
        cam = CameraSpec(z["intrinsics"], z["cam2world"])
        depth = z["depth"]
        return {"rgb": z["rgb"], "xyz": np.stack([depth_to_xyz(d, cam) for d in depth]), "valid": depth > 0,
                "intrinsics": z["intrinsics"], "cam2world": z["cam2world"], "instruction": str(z["instruction"]),
                "source": str(z["source"]), "success": bool(z["success"])}


# -- LeRobot sources -------------------------------------------------------------------------
def _fingerprint(root: Path) -> str:
    files = sorted(p for p in Path(root).rglob("*") if p.is_file())
    return short_hash([(str(p.relative_to(root)), p.stat().st_size) for p in files], 12)


def _lerobot_clips(root: Path, n: int, frames: int, stride: int) -> list[dict]:
    """The first chunk of up to n episodes of a LeRobot v3 folder, through the importer; XYZ from its
    per-frame depth and cameras (the geometry extras `harness demos` writes beside LeRobot's layout)."""
    from tasks.chunks import chunk_indices
    from tasks.demos import read_episode
    from tasks.importers import LeRobotV3

    ds = LeRobotV3(root)
    if "geometry_path" not in ds.info.get("pointaction", {}):
        raise HarnessError(f"{root}/meta/info.json: no pointaction.geometry_path, so no per-frame depth and cameras "
                           "to make XYZ from; a corpus needs RGB + XYZ: record the dataset's depth and camera "
                           "poses in that layout (tasks/demos.py documents it), or pretrain on RGB elsewhere")
    out = []
    for e in [int(x) for x in ds.episodes["episode_index"]][:n]:
        length = int(ds.episodes[ds.episodes["episode_index"] == e].iloc[0]["length"])
        fi, _ = chunk_indices(length, frames, stride)
        ep = read_episode(root, e, indices=fi)
        out.append({"rgb": ep["rgb"], "xyz": ep["xyz"], "valid": ep["depth"] > 0, "intrinsics": ep["intrinsics"][0],
                    "cam2world": ep["cam2world"][0], "instruction": ep.get("instruction", ""),
                    "source": f"{root.name}#{e}", "success": True})
    return out
