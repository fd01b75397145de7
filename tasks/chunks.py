"""The chunk time base shared by demos, decoders, the 4D model and the oracle.

A chunk is `frames` (49, the paper's clip length) steps; chunk step j is control step j * stride
(`stride` = STEPS_PER_CHUNK_STEP, harness/core/api.py). Frame j is the observation at control step
j * stride; action j is the ee_pose target held over control steps j * stride ... j * stride +
stride - 1. An episode that ends (success) before the chunk does is padded with its last frame and
action: the robot holds where it finished. Using one fixed time base everywhere is what lets the
decoder trained on demos run on a generated clip and on an expert's replayed future.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Iterator

import numpy as np

from harness.core.api import PAPER_FRAMES, STEPS_PER_CHUNK_STEP, Policy
from harness.core.registry import import_target
from tasks.control import ee_converter
from tasks.rollout import Rollout


def chunk_indices(length: int, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP,
                  start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(frame indices, action indices) of the chunk that starts at control step `start` of an
    episode of `length` control steps (clipped to the episode)."""
    j = np.arange(frames)
    last = max(length - 1, 0)
    return np.minimum(start + j * stride, last), np.minimum(start + j * stride + stride - 1, last)


# Control steps an expert run goes on after its first success (capped by the horizon). Success checks
# are thresholds (PickCube: the cube within 2.5 cm of the goal), so a run cut at its first success
# ends on the boundary (PickCube: 2.4 cm), and a decoder taught such ends has almost no margin.
# Settled, the expert finishes its motion (PickCube: 0.8 cm from the goal after ~10 steps), so the
# demos, the oracle's future and the 4D truth end where the expert was going.
SETTLE_STEPS = 16


def expert_policy(task, seed: int) -> Policy:
    """A fresh scripted expert of a task instance for the episode of `seed` (privileged: it reads the
    simulator state in Observation.privileged)."""
    cls = type(task)
    if cls.expert is None:
        raise ValueError(f"task {cls.name!r} has no scripted expert")
    factory = import_target(cls.expert, f"expert of {cls.name!r}")
    return factory(cls, task.spec, seed, **cls.expert_args)


def expert_rollout(task, seed: int, settle: int = SETTLE_STEPS) -> Rollout:
    """The task's scripted expert from `seed` in native control, every step observed, until `settle`
    steps after its first success or the horizon (iterate it for its steps)."""
    if type(task).expert is None:
        raise ValueError(f"task {type(task).name!r} has no scripted expert")
    return Rollout(task, lambda: expert_policy(task, seed), seed, settle=settle, observe_every_step=True)


def expert_chunk(task, seed: int, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP,
                 start: int = 0) -> dict:
    """Run the expert of a rendered task from `seed` and return its chunk from control step `start`
    in the chunk time base: rgb, xyz, robot_mask, valid (T, H, W[, 3]), ee_pose (T, 7), state (T, D), success, length.
    This is the ground-truth 4D future of that seed: the oracle's input and the 4D metrics' truth."""
    conv = ee_converter(task)
    run = expert_rollout(task, seed)
    obs_seen, ee = [], []
    for step in run:
        obs_seen.append(step.obs)
        ee.append(conv.from_native(step.action, step.result.obs))
    fi, ai = chunk_indices(len(ee), frames, stride, start)
    picked = [obs_seen[i] for i in fi]
    if picked[0].rgb is None:
        raise ValueError(f"task {task.spec.name!r} was built without a camera; the 4D future needs render=True")
    return {"rgb": np.stack([o.rgb for o in picked]), "xyz": np.stack([o.xyz for o in picked]),
            "robot_mask": np.stack([o.robot_mask for o in picked]),
            "valid": np.stack([o.depth > 0 for o in picked]), "state": np.stack([o.proprio for o in picked]),
            "ee_pose": np.stack([ee[i] for i in ai]), "camera": picked[0].camera, "success": run.success,
            "length": len(ee)}


def demo_chunks(root: Path, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> Iterator[dict]:
    """Each recorded demo's first chunk, in the same layout as `expert_chunk` (plus episode_index)."""
    import pandas as pd

    from tasks.demos import read_episode
    from tasks.importers import LeRobotV3

    ds = LeRobotV3(root)
    data = pd.read_parquet(Path(root) / ds.info["data_path"].format(chunk_index=0, file_index=0))
    for e in ds.episodes["episode_index"]:
        e = int(e)
        rows = data[data["episode_index"] == e].sort_values("frame_index")
        ee_all = np.array(rows["action.ee_pose"].tolist(), np.float32)
        fi, ai = chunk_indices(len(ee_all), frames, stride)
        ep = read_episode(root, e, indices=fi)
        yield {"rgb": ep["rgb"], "xyz": ep["xyz"], "robot_mask": ep["robot_mask"], "valid": ep["depth"] > 0,
               "state": ep["state"], "ee_pose": ee_all[ai], "episode_index": e,
               "intrinsics": ep["intrinsics"][0], "cam2world": ep["cam2world"][0]}


# Demo chunks this process has read, with their arrays' bytes, oldest first. A suite trains several
# parts on one task's demos (a decoder per variant, the world model, the segmenter, the depth net),
# one unit at a time per worker, tasks interleaved; decoding 80 demos' videos costs 10-20 s each time.
# The cap (bytes of arrays held) keeps a paper-size dataset from being held: past it, the oldest go.
_READ: OrderedDict = OrderedDict()
READ_CACHE_BYTES = 2 << 30


def _fingerprint(root: Path) -> tuple:
    # Size and mtime of every file: a folder re-recorded in place is read again.
    return tuple((str(p.relative_to(root)), p.stat().st_size, p.stat().st_mtime_ns)
                 for p in sorted(root.rglob("*")) if p.is_file())


def _nbytes(clip: dict) -> int:
    return sum(v.nbytes for v in clip.values() if isinstance(v, np.ndarray))


def shared_demo_chunks(root: Path, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> list[dict]:
    """`demo_chunks` as a list, read once per process while the folder is unchanged. Its arrays are
    read-only, so no trainer can change what the next one reads (a trainer that writes must copy)."""
    root = Path(root).resolve()
    key = (str(root), frames, stride, _fingerprint(root))
    if key in _READ:
        _READ.move_to_end(key)
        return _READ[key][0]
    clips = list(demo_chunks(root, frames, stride))
    for clip in clips:
        for v in clip.values():
            if isinstance(v, np.ndarray):
                v.flags.writeable = False
    size = sum(_nbytes(c) for c in clips)
    if size > READ_CACHE_BYTES:
        return clips  # too big to hold: the caller has it, the next caller reads again
    _READ[key] = (clips, size)
    while sum(n for _, n in _READ.values()) > READ_CACHE_BYTES:
        _READ.popitem(last=False)
    return clips
