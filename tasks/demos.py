"""Demonstrations in the LeRobot v3 layout, recorded from a task's scripted expert.

    DIR/meta/info.json                     codebase_version v3.0, features, path templates
    DIR/meta/tasks.parquet                 task string -> task_index
    DIR/meta/episodes/chunk-000/file-000.parquet   one row per episode (lengths, index ranges, video times)
    DIR/meta/stats.json                    per-feature mean / std / min / max
    DIR/meta/failures.jsonl                expert episodes that failed (kept out of the data, never dropped silently)
    DIR/data/chunk-000/file-000.parquet    one row per frame: observation.state, action, indices, timestamp
    DIR/videos/observation.images.<cam>/chunk-000/file-000.mp4   RGB of all episodes, back to back
    DIR/geometry/episode_<i>.npz           lossless extras: float32 depth, robot mask, camera per frame

LeRobot tools read the RGB / state / action part. The XYZ pointmap is not stored: it is recomputed
on read from the float32 depth and the camera, with the same function that made it while recording,
so it is bit-identical (and 4x smaller on disk). Frames are downsampled to 49 on read (`frames=49`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.core.api import PAPER_FRAMES, STEPS_PER_CHUNK_STEP, CameraSpec, DemoSet
from harness.core.errors import HarnessError
from harness.core.geometry import depth_to_xyz
from tasks.importers import LeRobotV3, downsample_indices  # noqa: F401  (re-exported)

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"


@dataclass(frozen=True)
class DemoConfig:
    task: str
    n: int = 100
    robot: str | None = None  # None: the task's own robot
    seed_start: int = 0  # training seeds (disjoint from the suites' test seeds, which start at 100000)
    max_attempts: int | None = None  # default 2 n
    image_size: tuple[int, int] = (128, 128)


def _video_key(task) -> str:
    cam = getattr(task, "camera", None) or "base_camera"
    return f"observation.images.{cam}"


def record_demos(cfg: DemoConfig, cls: type, out: Path, progress=print) -> dict:
    """Record `cfg.n` successful expert episodes of task class `cls` (registered as `cfg.task`) into `out`."""
    import cv2
    import pandas as pd

    from tasks.base import TaskOptions
    from tasks.chunks import expert_rollout

    out = Path(out)
    if (out / "meta" / "info.json").exists():
        raise HarnessError(f"{out} already holds a dataset; choose another --out or remove it")
    if cls.name != cfg.task:
        raise HarnessError(f"DemoConfig.task {cfg.task!r} names another task than class {cls.__qualname__} "
                           f"({cls.name!r})")
    if cfg.robot not in (None, cls.robot):
        raise HarnessError(f"task {cfg.task!r} runs robot {cls.robot!r}; robot {cfg.robot!r} needs its own "
                           f"task entry (see `harness list tasks`)")
    if cls.expert is None:
        raise HarnessError(f"task {cfg.task!r} has no scripted expert to record")
    regime = cls.regimes[0]
    task = cls(TaskOptions(render=True, image_size=cfg.image_size, regime=regime))
    spec = task.spec
    from tasks.control import ee_converter

    to_ee = ee_converter(task)  # each native action also in the cross-simulator ee_pose convention
    key = _video_key(task)
    h, w = cfg.image_size
    fps = int(round(1 / spec.control_dt))
    for sub in ("meta/episodes/chunk-000", "data/chunk-000", f"videos/{key}/chunk-000", "geometry"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    video = cv2.VideoWriter(str(out / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)),
                            cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    frames, episodes, failures = [], [], []
    t0 = time.perf_counter()
    attempts = cfg.max_attempts or 2 * cfg.n
    seed = cfg.seed_start
    try:
        while len(episodes) < cfg.n and seed < cfg.seed_start + attempts:
            run = expert_rollout(task, seed)
            ep_obs, ep_act, ep_ee = [], [], []  # one observation per action: the frame it was chosen on
            for step in run:
                ep_obs.append(step.obs)
                ep_act.append(step.action)
                ep_ee.append(to_ee.from_native(step.action, step.result.obs))
            if not run.success:
                failures.append({"seed": seed, "steps": len(ep_act), "reason": "timeout",
                                 "policy_info": run.policy.episode_info()})
                seed += 1
                continue
            idx = len(episodes)
            start = sum(e["length"] for e in episodes)
            for i, (o, a, ee) in enumerate(zip(ep_obs, ep_act, ep_ee)):
                video.write(o.rgb[..., ::-1])
                frames.append({"observation.state": o.proprio.tolist(), "action": a.tolist(),
                               "action.ee_pose": ee.tolist(),
                               "timestamp": i / fps, "frame_index": i, "episode_index": idx,
                               "index": start + i, "task_index": 0})
            np.savez_compressed(
                out / "geometry" / f"episode_{idx:06d}.npz",
                depth=np.stack([o.depth for o in ep_obs]), robot_mask=np.stack([o.robot_mask for o in ep_obs]),
                intrinsics=np.stack([o.camera.intrinsics for o in ep_obs]),
                cam2world=np.stack([o.camera.cam2world for o in ep_obs]))
            t_from = start / fps
            episodes.append({"episode_index": idx, "tasks": [cls.instruction], "length": len(ep_act),
                             "seed": seed, "data/chunk_index": 0, "data/file_index": 0,
                             "dataset_from_index": start, "dataset_to_index": start + len(ep_act),
                             f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                             f"videos/{key}/from_timestamp": t_from,
                             f"videos/{key}/to_timestamp": t_from + len(ep_act) / fps,
                             "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            seed += 1
            progress(f"[demos {cfg.task}] {len(episodes)}/{cfg.n} recorded, {len(failures)} failed, "
                     f"{time.perf_counter() - t0:.0f} s")
    finally:
        video.release()
        task.close()
    if not episodes:
        raise HarnessError(f"the expert of {cfg.task!r} succeeded on none of {seed - cfg.seed_start} seeds")
    data = pd.DataFrame(frames)
    data.to_parquet(out / DATA_PATH.format(chunk_index=0, file_index=0), index=False)
    pd.DataFrame(episodes).to_parquet(out / EPISODES_PATH, index=False)
    pd.DataFrame({"task_index": [0]}, index=pd.Index([cls.instruction], name="task")).to_parquet(
        out / "meta" / "tasks.parquet")
    with open(out / "meta" / "failures.jsonl", "w") as fh:
        for f in failures:
            fh.write(json.dumps(f, default=str) + "\n")
    state = np.array(data["observation.state"].tolist(), np.float32)
    action = np.array(data["action"].tolist(), np.float32)
    stats = {name: {"mean": x.mean(0).tolist(), "std": x.std(0).tolist(), "min": x.min(0).tolist(),
                    "max": x.max(0).tolist(), "count": [len(x)]}
             for name, x in (("observation.state", state), ("action", action))}
    (out / "meta" / "stats.json").write_text(json.dumps(stats, indent=2))
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": cls.robot, "total_episodes": len(episodes),
        "total_frames": len(frames), "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200, "fps": fps, "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH,
        "features": {
            key: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                  "info": {"video.height": h, "video.width": w, "video.codec": "mp4v",
                           "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                           "video.channels": 3, "has_audio": False}},
            "observation.state": {"dtype": "float32", "shape": [spec.proprio_dim], "names": None},
            "action": {"dtype": "float32", "shape": [spec.action_dim], "names": None},
            # The same actions as world-frame end-effector targets + gripper (tasks/control.py).
            "action.ee_pose": {"dtype": "float32", "shape": [7],
                               "names": ["x", "y", "z", "rx", "ry", "rz", "gripper"]},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
        },
        # Not LeRobot features: this harness's lossless geometry, and how to read it.
        "pointaction": {
            "task": cfg.task, "simulator": cls.simulator, "control": spec.control,
            "ee_control": "ee_pose: world-frame target [x y z rx ry rz] + gripper (-1 open, +1 closed)",
            "regime": regime,
            "seeds": [e["seed"] for e in episodes], "failed_seeds": [f["seed"] for f in failures],
            "geometry_path": "geometry/episode_{episode_index:06d}.npz",
            "geometry": {"depth": "float32 (T, H, W) metres along the optical axis, 0 = no return",
                         "robot_mask": "bool (T, H, W), the simulator's robot segmentation",
                         "intrinsics": "float64 (T, 3, 3) OpenCV", "cam2world": "float64 (T, 4, 4) OpenCV axes",
                         "xyz": "not stored: harness.core.geometry.depth_to_xyz(depth, camera), bit-identical"},
        },
    }
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    return {"episodes": len(episodes), "failures": len(failures), "frames": len(frames),
            "wall_s": time.perf_counter() - t0}


def read_episode(root: Path, episode: int, frames: int | None = PAPER_FRAMES, indices=None) -> dict:
    """One recorded episode: the LeRobot part (rgb, state, action) through the v3 reader, plus the
    lossless geometry (depth, robot mask, cameras) and the XYZ rebuilt from it; downsampled to
    `frames` (the paper's 49) unless frames is None, or taken at explicit frame `indices`."""
    ds = LeRobotV3(root)
    out = ds.episode(episode, frames=None if indices is not None else frames)
    if indices is not None:
        sel = np.asarray(indices, int)
        out = {k: (v[sel] if isinstance(v, np.ndarray) else v) for k, v in out.items()}
        out["indices"] = sel
    geo = np.load(Path(root) / ds.info["pointaction"]["geometry_path"].format(episode_index=episode))
    sel = out["indices"]
    out.update(depth=geo["depth"][sel], robot_mask=geo["robot_mask"][sel], intrinsics=geo["intrinsics"][sel],
               cam2world=geo["cam2world"][sel])
    out["xyz"] = np.stack([depth_to_xyz(geo["depth"][i], CameraSpec(geo["intrinsics"][i], geo["cam2world"][i]))
                           for i in sel])
    return out


class RecordedDemos(DemoSet):
    """A folder `record_demos` wrote, as the training set a TrainRequest hands `fit`."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        if not (self.root / "meta" / "info.json").is_file():
            raise HarnessError(f"{self.root}: no meta/info.json; not a demo folder (record one with `harness demos`)")

    @property
    def key(self) -> str:
        # The folder's name is a hash of what recorded it (task, version, seeds, image size).
        return self.root.name

    @property
    def path(self) -> Path:
        return self.root

    @property
    def instruction(self) -> str:
        import pandas as pd

        return str(pd.read_parquet(self.root / "meta" / "tasks.parquet").index[0])

    def chunks(self, frames: int = PAPER_FRAMES, stride: int = STEPS_PER_CHUNK_STEP) -> list[dict]:
        from tasks.chunks import shared_demo_chunks

        return shared_demo_chunks(self.root, frames, stride)
