"""The `replay` regime (the real-replay suite's offline evaluation): a policy is shown the first frame of a
recorded held-out episode and its first chunk is scored against what the recording did, without a
simulator in the loop. The recordings are a LeRobot v3 folder (tasks/demos.py's layout): by default the
scripted expert's runs from the suite's test seeds, recorded into the cache on first need and read back
through the same reader; or a lab's own recordings, named per task in the suite (`replay_data`), so
the same offline numbers come from real data.

Per episode (harness/episode_metrics.py): `action_error`, the time-aligned mean distance between the
chunk's end-effector targets and the recording's, and `path_error`, the symmetric mean nearest-point
distance between the two end-effector paths (the route, whatever the speed); each with the floors of a
policy that holds its pose (`_hold`) and of one blind to its observation (`_blind`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from harness.core.api import Episode, Observation
from harness.core.geometry import CameraSpec
from harness.units import EvalUnit

REPLAY = "replay"


def recording_source(cache_dir: Path, task: str, task_version: int, test_start: int, episodes: int,
                     image_size: tuple[int, int], data: str | None) -> dict:
    """What a replay unit reads its episode from (EvalUnit.replay_source): a lab's folder, or the
    held-out expert recordings of the test seeds in the cache."""
    if data is not None:
        return {"path": str(Path(data).resolve())}
    return {"cache_dir": str(Path(cache_dir).resolve()), "task": task, "version": task_version,
            "seeds": [test_start, episodes], "image_size": list(image_size)}


def dataset_key(path: Path) -> str:
    """A content id of a lab's recordings (what enters the ids of units scored on them)."""
    from harness.core.identity import short_hash

    files = sorted(p for p in Path(path).rglob("*") if p.is_file())
    return short_hash([(str(p.relative_to(path)), p.stat().st_size) for p in files], 16)


def _folder(source: dict, log=lambda m: None) -> Path:
    if "path" in source:
        return Path(source["path"])
    from harness.training import ensure_demos

    return ensure_demos(Path(source["cache_dir"]), source["task"], source["version"], tuple(source["seeds"]),
                        tuple(source["image_size"]), log)


def recorded_episode(source: dict, seed: int, index: int) -> dict | None:
    """The recording's episode for a unit: by seed where the recording names seeds (the harness's own),
    else the index-th episode (a lab's). None: no such episode (e.g. the expert failed at that seed)."""
    from tasks.chunks import shared_demo_chunks
    from tasks.importers import LeRobotV3

    root = _folder(source)
    clips = shared_demo_chunks(root)
    eps = LeRobotV3(root).episodes
    if "seed" in eps.columns and "path" not in source:
        match = eps.index[eps["seed"] == seed].tolist()
        if not match:
            return None
        want = int(eps.loc[match[0], "episode_index"])
        return next((c for c in clips if c["episode_index"] == want), None)
    return clips[index] if index < len(clips) else None


def first_observation(clip: dict, instruction: str) -> Observation:
    """The recording's first frame as the policy sees it (the gen4d suite's, with the clip's camera)."""
    from harness.gen4d import first_observation as from_truth

    cam = CameraSpec(np.asarray(clip["intrinsics"], np.float64), np.asarray(clip["cam2world"], np.float64))
    return from_truth({**clip, "camera": cam}, instruction)


def run_replay_unit(unit: EvalUnit, state) -> dict:
    """One replay record: the identity fields, `metrics` (action and path errors with their floors), timings;
    `success` is null (nothing was executed)."""
    from harness.catalog import TASKS
    from harness.episode import _identity
    from harness.episode_metrics import action_error, path_error

    t0 = time.perf_counter()
    method = state.method(unit)
    cls = TASKS.get(unit.task)
    t = time.perf_counter()
    clip = recorded_episode(unit.replay_source, unit.seed, unit.episode)
    read_s = time.perf_counter() - t
    base = {**_identity(unit), "success": None, "steps": 0}
    if clip is None:
        return {**base, "failure": "no_recording", "metrics": {}, "wall_s": round(time.perf_counter() - t0, 4),
                "timings": {"read_s": round(read_s, 4)}}
    spec = state.task(unit.task, cls.regimes[0], False, unit.image_size, role="shadow").spec
    obs = first_observation(clip, cls.instruction)
    t = time.perf_counter()
    policy = method.policy(spec, Episode(unit.seed))
    policy.reset(obs)
    chunk = policy.act(obs)
    act_s = time.perf_counter() - t
    start = np.asarray(clip["ee_pose"][0][:3], np.float64)
    recorded, blind = np.asarray(clip["ee_pose"]), state.blind_rows(unit)
    metrics = {**action_error(chunk, start, recorded, blind), **path_error(chunk, start, recorded, blind)}
    return {**base, "failure": None, "metrics": metrics, "policy_info": policy.episode_info(),
            "wall_s": round(time.perf_counter() - t0, 4), "timings": {"read_s": round(read_s, 4), "act_s": round(act_s, 4)}}
