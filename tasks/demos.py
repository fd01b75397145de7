"""Demonstrations in the LeRobot v3 layout, recorded from a task's scripted expert.

    DIR/meta/info.json                     codebase_version v3.0, features, path templates
    DIR/meta/tasks.parquet                 task string -> task_index
    DIR/meta/episodes/chunk-000/file-000.parquet   one row per episode (lengths, index ranges, video times,
                                           and the episode's stats/<feature>/<stat>)
    DIR/meta/stats.json                    per-feature min / max / mean / std / count / q01..q99, as LeRobot
                                           computes them (images per channel in [0, 1], shape (3, 1, 1))
    DIR/meta/failures.jsonl                expert episodes that failed (kept out of the data, never dropped silently)
    DIR/data/chunk-000/file-000.parquet    one row per frame: observation.state, action, indices, timestamp
    DIR/videos/observation.images.<cam>/chunk-000/file-000.mp4   RGB of all episodes, back to back
    DIR/geometry/episode_<i>.npz           lossless extras: float32 depth, robot mask, camera per frame

LeRobot tools read the RGB / state / action part. The video is encoded as `DemoConfig.codec` says:
av1 (what LeRobot writes: SVT-AV1, its settings, and the default of `harness demos`), h264, or mp4v
(the training cache's demos, whose frames committed references were trained on; OpenCV's writer).
The XYZ pointmap is not stored: it is recomputed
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
from harness.core.progress import Meter
from tasks.importers import (  # noqa: F401  (AV_REQUIREMENT, video_info re-exported)
    AV_REQUIREMENT, LeRobotV3, downsample_indices, inside_dataset, reading, video_info)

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
    # The video codec: "av1" | "h264" | "mp4v" (VIDEO_CODECS). mp4v stays the default because the
    # training cache's demos (harness/training.py ensure_demos) are recorded with it, and committed
    # regression references were trained on their frames; `harness demos` defaults to av1 (LeRobot's).
    codec: str = "mp4v"


# What each DemoConfig.codec is written with. av1 and h264 with LeRobot's own settings (a key frame
# every 2 frames, crf 30, SVT-AV1 at preset 12), so the dataset is encoded as one of LeRobot's. mp4v
# keeps OpenCV's writer: PyAV's mpeg4 encoder (a newer FFmpeg) does not give the same frames back.
VIDEO_CODECS = {
    "av1": (("libsvtav1", {"g": "2", "crf": "30", "preset": "12"}),
            ("libaom-av1", {"g": "2", "crf": "30", "cpu-used": "8", "row-mt": "1"})),
    "h264": (("libx264", {"g": "2", "crf": "30"}),),
    "mp4v": (("opencv-mp4v", {}),),
}


class VideoWriter:
    """One mp4 of RGB frames, appended in order, frame i shown at i / fps (exact: pts i in 1/fps)."""

    def __init__(self, path: Path, codec: str, fps: int, width: int, height: int) -> None:
        if codec not in VIDEO_CODECS:
            raise HarnessError(f"video codec {codec!r}: choose one of {sorted(VIDEO_CODECS)}")
        self.path, self.codec, self.fps, self.frames = Path(path), codec, int(fps), 0
        self.size = (int(height), int(width))
        if codec == "mp4v":
            import cv2

            self._cv2 = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
            return
        import os
        from fractions import Fraction

        import av

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its configuration to stderr at level info
        encoder, options = self._encoder(av, codec)
        self._cv2 = None
        self._container = av.open(str(path), "w")
        try:
            self._stream = self._container.add_stream(encoder, rate=self.fps, options=dict(options))
            self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, "yuv420p"
            self._stream.time_base = Fraction(1, self.fps)
        except BaseException:
            self._container.close()
            raise
        self._time_base = Fraction(1, self.fps)

    @staticmethod
    def _encoder(av, codec: str) -> tuple[str, dict]:
        for name, options in VIDEO_CODECS[codec]:
            try:
                av.codec.Codec(name, "w")
            except Exception:  # noqa: BLE001 - not in this build
                continue
            return name, options
        names = " or ".join(n for n, _ in VIDEO_CODECS[codec])
        raise HarnessError(f"this PyAV ({av.__version__}) has no {codec} encoder ({names}): pip install "
                           f"'{AV_REQUIREMENT}' (its wheels ship SVT-AV1 and x264), or choose --codec mp4v")

    def write(self, rgb: np.ndarray) -> None:
        if rgb.shape[:2] != self.size:
            raise HarnessError(f"{self.path}: a {rgb.shape[1]}x{rgb.shape[0]} frame in a "
                               f"{self.size[1]}x{self.size[0]} video")
        if self._cv2 is not None:
            self._cv2.write(np.ascontiguousarray(rgb[..., ::-1]))
        else:
            import av

            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb, dtype=np.uint8), format="rgb24")
            frame.pts, frame.time_base = self.frames, self._time_base
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._cv2 is not None:
            self._cv2.release()
            return
        try:
            for packet in self._stream.encode():
                self._container.mux(packet)
        finally:
            self._container.close()


# Statistics as LeRobot (0.4.x) computes them: per episode, for every feature but strings, then
# aggregated over episodes. A feature's values are rows of vectors (an image: its pixels, per channel).
STATS_QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
_QUANTILE_BINS = 5000


def _quantile_keys() -> list[str]:
    return [f"q{int(q * 100):02d}" for q in STATS_QUANTILES]


def _vector_stats(x: np.ndarray, count: int) -> dict[str, np.ndarray]:
    """min / max / mean / std / count and the quantiles of rows `x` (N, D), the quantiles read off a
    5000-bin histogram per dimension between its min and max, as LeRobot's RunningQuantileStats does.
    Integers and uint8 pixels are promoted before squaring (LeRobot 0.4.4's uint8 squares overflowed)."""
    x = x.reshape(-1, x.shape[-1])
    x = x.astype(np.result_type(x.dtype, np.float32), copy=False)
    if len(x) < 2:
        stats = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0), "count": np.array([count])}
        for k in _quantile_keys():
            stats[k] = stats["mean"].copy()
        return stats
    mean, mean_sq = np.mean(x, axis=0), np.mean(x ** 2, axis=0)
    lo, hi = np.min(x, axis=0), np.max(x, axis=0)
    stats = {"min": lo, "max": hi, "mean": mean, "std": np.sqrt(np.maximum(0, mean_sq - mean ** 2)),
             "count": np.array([count])}
    quantiles = {k: np.empty(x.shape[1]) for k in _quantile_keys()}
    for i in range(x.shape[1]):
        edges = np.linspace(lo[i] - 1e-10, hi[i] + 1e-10, _QUANTILE_BINS + 1)
        cum = np.cumsum(np.histogram(x[:, i], bins=edges)[0].astype(float))
        for q, k in zip(STATS_QUANTILES, _quantile_keys()):
            target = q * len(x)
            j = int(np.searchsorted(cum, target))
            if j == 0:
                quantiles[k][i] = edges[0]
            elif j >= len(cum):
                quantiles[k][i] = edges[-1]
            else:
                before, inside = cum[j - 1], cum[j] - cum[j - 1]
                quantiles[k][i] = edges[j] if inside == 0 else \
                    edges[j] + (target - before) / inside * (edges[j + 1] - edges[j])
    stats.update(quantiles)
    return stats


def _image_sample(length: int) -> np.ndarray:
    """The frames of an episode LeRobot takes for image stats: all up to 100, then ~length^0.75."""
    n = length if length < 100 else max(100, min(int(length ** 0.75), 10_000))
    return np.round(np.linspace(0, length - 1, n)).astype(int)


def episode_stats(columns: dict[str, np.ndarray], image_keys=()) -> dict[str, dict[str, np.ndarray]]:
    """One episode's stats per feature, as LeRobot's compute_episode_stats: a vector feature (T, D)
    per dimension, shape (D,); a scalar feature (T,) shape (1,); an image feature (T, H, W, 3) uint8 per
    channel over the sampled frames (downsampled from 300 px up), in [0, 1], shape (3, 1, 1), count the
    frames sampled."""
    out = {}
    for name, x in columns.items():
        x = np.asarray(x)
        if name in image_keys:
            imgs = x[_image_sample(len(x))]
            h, w = imgs.shape[1:3]
            if max(h, w) >= 300:
                step = int(w / 150) if w > h else int(h / 150)
                imgs = imgs[:, ::step, ::step]
            s = _vector_stats(imgs.reshape(-1, imgs.shape[-1]), len(imgs))
            out[name] = {k: v if k == "count" else (v / 255.0).reshape(-1, 1, 1) for k, v in s.items()}
        else:
            s = _vector_stats(x.reshape(len(x), -1), len(x))
            out[name] = s if x.ndim > 1 else {k: v.reshape(1) if k != "count" else v for k, v in s.items()}
    return out


def aggregate_stats(per_episode: list[dict]) -> dict[str, dict[str, np.ndarray]]:
    """Dataset stats from episode stats, folded in recording order as LeRobot does at each saved
    episode: min of mins, max of maxes, count-weighted mean, pooled variance, count-weighted quantiles."""
    total = None
    for ep in per_episode:
        total = ep if total is None else {k: _aggregate_feature([total[k], ep[k]]) if k in total and k in ep
                                          else (total.get(k) or ep[k]) for k in {*total, *ep}}
    return total or {}


def _aggregate_feature(parts: list[dict]) -> dict[str, np.ndarray]:
    means = np.stack([p["mean"] for p in parts])
    variances = np.stack([p["std"] ** 2 for p in parts])
    counts = np.stack([p["count"] for p in parts])
    total = counts.sum(axis=0)
    while counts.ndim < means.ndim:
        counts = np.expand_dims(counts, -1)
    mean = (means * counts).sum(axis=0) / total
    variance = ((variances + (means - mean) ** 2) * counts).sum(axis=0) / total
    out = {"min": np.min(np.stack([p["min"] for p in parts]), axis=0),
           "max": np.max(np.stack([p["max"] for p in parts]), axis=0),
           "mean": mean, "std": np.sqrt(variance), "count": total}
    for k in _quantile_keys():
        if all(k in p for p in parts):
            out[k] = (np.stack([p[k] for p in parts]) * counts).sum(axis=0) / total
    return out


def _jsonable(stats: dict) -> dict:
    return {f: {k: np.asarray(v).tolist() for k, v in s.items()} for f, s in stats.items()}


def _video_key(task) -> str:
    cam = getattr(task, "camera", None) or "base_camera"
    return f"observation.images.{cam}"


def record_demos(cfg: DemoConfig, cls: type, out: Path, progress=print) -> dict:
    """Record `cfg.n` successful expert episodes of task class `cls` (registered as `cfg.task`) into `out`,
    the video encoded as `cfg.codec`. Its progress shows as a Meter (harness/core/progress.py); `progress`
    is kept for callers that pass a log, and is not called per episode any more."""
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
    if cfg.codec not in VIDEO_CODECS:
        raise HarnessError(f"DemoConfig.codec {cfg.codec!r}: choose one of {sorted(VIDEO_CODECS)}")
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
    video_file = out / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
    try:
        video = VideoWriter(video_file, cfg.codec, fps, w, h)
    except BaseException:
        task.close()
        raise
    frames, episodes, failures, ep_stats = [], [], [], []
    t0 = time.perf_counter()
    attempts = cfg.max_attempts or 2 * cfg.n
    seed = cfg.seed_start
    meter = Meter(cfg.n, f"demos {cfg.task}", unit="demos")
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
                video.write(o.rgb)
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
            n = len(ep_act)
            # The columns as LeRobot holds them when it computes an episode's stats (its dtypes).
            ep_stats.append(episode_stats({
                key: np.stack([o.rgb for o in ep_obs]),
                "observation.state": np.stack([o.proprio for o in ep_obs]).astype(np.float32),
                "action": np.stack(ep_act).astype(np.float32), "action.ee_pose": np.stack(ep_ee).astype(np.float32),
                "timestamp": np.arange(n) / fps, "frame_index": np.arange(n), "episode_index": np.full(n, idx),
                "index": np.arange(start, start + n), "task_index": np.zeros(n, np.int64)}, image_keys=(key,)))
            episodes.append({"episode_index": idx, "tasks": [cls.instruction], "length": len(ep_act),
                             "seed": seed, "data/chunk_index": 0, "data/file_index": 0,
                             "dataset_from_index": start, "dataset_to_index": start + len(ep_act),
                             f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                             f"videos/{key}/from_timestamp": t_from,
                             f"videos/{key}/to_timestamp": t_from + len(ep_act) / fps,
                             "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            seed += 1
            meter.advance(note=f"{len(failures)} failed")
    finally:
        meter.close()
        video.close()
        task.close()
    if not episodes:
        raise HarnessError(f"the expert of {cfg.task!r} succeeded on none of {seed - cfg.seed_start} seeds")
    data = pd.DataFrame(frames)
    data.to_parquet(out / DATA_PATH.format(chunk_index=0, file_index=0), index=False)
    # Each episode's row carries its stats, flattened as LeRobot does: stats/<feature>/<stat>.
    rows = [{**e, **{f"stats/{feat}/{k}": np.asarray(v).tolist() for feat, st in es.items() for k, v in st.items()}}
            for e, es in zip(episodes, ep_stats)]
    pd.DataFrame(rows).to_parquet(out / EPISODES_PATH, index=False)
    pd.DataFrame({"task_index": [0]}, index=pd.Index([cls.instruction], name="task")).to_parquet(
        out / "meta" / "tasks.parquet")
    with open(out / "meta" / "failures.jsonl", "w") as fh:
        for f in failures:
            fh.write(json.dumps(f, default=str) + "\n")
    (out / "meta" / "stats.json").write_text(json.dumps(_jsonable(aggregate_stats(ep_stats)), indent=4))
    vinfo = video_info(video_file)  # the stream as LeRobot's get_video_info describes it
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": cls.robot, "total_episodes": len(episodes),
        "total_frames": len(frames), "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200, "fps": fps, "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH,
        "features": {
            key: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                  "info": {"video.height": vinfo["video.height"], "video.width": vinfo["video.width"],
                           "video.codec": vinfo["video.codec"], "video.pix_fmt": vinfo["video.pix_fmt"],
                           "video.is_depth_map": False, "video.fps": int(round(vinfo["video.fps"] or fps)),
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
    with reading(f"{root}: episode {episode}'s geometry"):
        return _with_geometry(Path(root), ds, episode, out, indices)


def _with_geometry(root: Path, ds: LeRobotV3, episode: int, out: dict, indices) -> dict:
    if indices is not None:
        sel = np.asarray(indices, int)
        out = {k: (v[sel] if isinstance(v, np.ndarray) else v) for k, v in out.items()}
        out["indices"] = sel
    extra = ds.info.get("pointaction")
    template = extra.get("geometry_path") if isinstance(extra, dict) else None
    if not isinstance(template, str):
        raise HarnessError(f"{ds.info_path}: no pointaction.geometry_path template (a demo folder `harness demos` "
                           "records has one: the lossless depth, robot mask and cameras per episode)")
    rel = template.format(episode_index=episode)
    geo = np.load(inside_dataset(root, rel, "pointaction.geometry_path", ds.info_path), allow_pickle=False)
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
