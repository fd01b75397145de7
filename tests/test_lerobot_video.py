"""LeRobot v3 datasets both ways: the importer reads, frame-exact, what LeRobot and the public
conversions write (AV1, H.264, HEVC, mpeg4; several episodes per file, episodes starting mid-GOP,
several files and chunks), reports undecodable streams and inconsistent metadata by file and field;
`record_demos` writes AV1 datasets with LeRobot's info.json fields and stats.

The fixtures are made here with PyAV's own encoders in LeRobot's layout (lerobot itself is not a
dependency: it pulls a CUDA build of torch)."""

import json
import os
import shutil
from fractions import Fraction
from pathlib import Path
from types import SimpleNamespace

import av
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from harness.core.errors import HarnessError
from tasks import importers
from tasks.importers import LeRobotV3

os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1's configuration banner

FPS = 10
H = W = 32
KEY = "observation.images.front"
LENGTHS = [12, 17, 9, 14, 11]
# (chunk, file, episodes): three episodes back to back in the first video file (the 2nd and 3rd start
# mid-GOP: key frames every 40), then a second file, then a second chunk (chunks_size 2).
VIDEO_FILES = [(0, 0, [0, 1, 2]), (0, 1, [3]), (1, 0, [4])]
DATA_FILES = [(0, 0, [0, 1]), (0, 1, [2, 3]), (1, 0, [4])]  # the data files roll over elsewhere
META_FILES = [(0, 0, [0, 1, 2]), (0, 1, [3, 4])]
# Encoders and settings as PyAV offers them: a long GOP (40 frames > any episode, no scene-cut key
# frames), so episodes start between key frames, and for AV1 also a short one (a key frame every 4).
ENCODERS = {"av1": ("av1", "libsvtav1", {"g": "40", "crf": "30", "preset": "12"}),
            "av1-gop4": ("av1", "libsvtav1", {"g": "4", "crf": "30", "preset": "12"}),
            "h264": ("h264", "libx264", {"g": "40", "crf": "23", "x264-params": "scenecut=0"}),  # B-frames
            "hevc": ("hevc", "libx265", {"g": "40", "crf": "28", "x265-params": "log-level=error:scenecut=0"}),
            "mpeg4": ("mpeg4", "mpeg4", {"g": "40", "qmax": "4", "sc_threshold": "1000000000"})}
STAT_KEYS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


def pattern(k: int, tint: int = 128) -> np.ndarray:
    """A 32x32 frame that spells k in 16 8x8 blocks (red bright where a bit is set, green its inverse)."""
    bits = (k >> np.arange(16)) & 1
    r = np.where(bits, 235, 20).astype(np.uint8).reshape(4, 4).repeat(8, 0).repeat(8, 1)
    return np.stack([r, 255 - r, np.full_like(r, tint)], -1)


def spelled(img: np.ndarray) -> int:
    """The k a decoded `pattern` frame spells (so a frame's identity survives lossy coding)."""
    blocks = img[..., 0].astype(float).reshape(4, 8, 4, 8).mean((1, 3)).reshape(-1)
    return int(((blocks > 128).astype(int) << np.arange(16)).sum())


def encode(path: Path, frames, codec: str) -> None:
    _, encoder, options = ENCODERS[codec]
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as c:
        s = c.add_stream(encoder, rate=FPS, options=dict(options))
        s.width, s.height, s.pix_fmt = W, H, "yuv420p"
        s.time_base = Fraction(1, FPS)
        for i, f in enumerate(frames):
            vf = av.VideoFrame.from_ndarray(f, format="rgb24")
            vf.pts = i
            for p in s.encode(vf):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def episode_values(e: int, n: int):
    rng = np.random.default_rng(e)
    return rng.normal(size=(n, 3)).astype(np.float32), rng.normal(size=(n, 4)).astype(np.float32)


def make_dataset(root: Path, codec: str, drop_last: int = 0) -> Path:
    """A LeRobot v3 dataset as LeRobot lays one out: frame k of the dataset spells k."""
    starts = np.concatenate([[0], np.cumsum(LENGTHS)])
    rows = {e: {"episode_index": e, "tasks": [f"task {e % 2}"], "length": LENGTHS[e],
                "dataset_from_index": int(starts[e]), "dataset_to_index": int(starts[e + 1])} for e in range(5)}
    for chunk, file, eps in VIDEO_FILES:
        frames, t = [], 0.0
        for e in eps:
            rows[e].update({f"videos/{KEY}/chunk_index": chunk, f"videos/{KEY}/file_index": file,
                            f"videos/{KEY}/from_timestamp": t, f"videos/{KEY}/to_timestamp": t + LENGTHS[e] / FPS})
            t += LENGTHS[e] / FPS
            frames += [pattern(k, 40 + 30 * e) for k in range(starts[e], starts[e + 1])]
        encode(root / f"videos/{KEY}/chunk-{chunk:03d}/file-{file:03d}.mp4",
               frames[:len(frames) - drop_last], codec)
    for chunk, file, eps in DATA_FILES:
        cols = {k: [] for k in ("observation.state", "action", "timestamp", "frame_index", "episode_index", "index",
                                "task_index")}
        for e in eps:
            rows[e].update({"data/chunk_index": chunk, "data/file_index": file})
            state, action = episode_values(e, LENGTHS[e])
            cols["observation.state"] += list(state)
            cols["action"] += list(action)
            cols["timestamp"] += list(np.arange(LENGTHS[e], dtype=np.float32) / np.float32(FPS))
            cols["frame_index"] += list(range(LENGTHS[e]))
            cols["episode_index"] += [e] * LENGTHS[e]
            cols["index"] += list(range(starts[e], starts[e + 1]))
            cols["task_index"] += [e % 2] * LENGTHS[e]
        table = pa.table({"observation.state": pa.array(cols["observation.state"], pa.list_(pa.float32(), 3)),
                          "action": pa.array(cols["action"], pa.list_(pa.float32(), 4)),
                          "timestamp": pa.array(cols["timestamp"], pa.float32()),
                          **{k: pa.array(cols[k], pa.int64()) for k in ("frame_index", "episode_index", "index",
                                                                       "task_index")}})
        (root / f"data/chunk-{chunk:03d}").mkdir(parents=True, exist_ok=True)
        pq.write_table(table, root / f"data/chunk-{chunk:03d}/file-{file:03d}.parquet")
    for chunk, file, eps in META_FILES:
        (root / f"meta/episodes/chunk-{chunk:03d}").mkdir(parents=True, exist_ok=True)
        pd.DataFrame([{**rows[e], "meta/episodes/chunk_index": chunk, "meta/episodes/file_index": file}
                      for e in eps]).to_parquet(root / f"meta/episodes/chunk-{chunk:03d}/file-{file:03d}.parquet")
    pd.DataFrame({"task_index": [0, 1]}, index=["task 0", "task 1"]).to_parquet(root / "meta/tasks.parquet")
    scalar = {"shape": [1], "names": None}
    info = {"codebase_version": "v3.0", "robot_type": "test", "total_episodes": 5, "total_frames": int(starts[-1]),
            "total_tasks": 2, "chunks_size": 2, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
            "fps": FPS, "splits": {"train": "0:5"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
            "features": {
                KEY: {"dtype": "video", "shape": [H, W, 3], "names": ["height", "width", "channels"],
                      "info": {"video.height": H, "video.width": W, "video.codec": ENCODERS[codec][0],
                               "video.pix_fmt": "yuv420p",
                               "video.is_depth_map": False, "video.fps": FPS, "video.channels": 3,
                               "has_audio": False}},
                "observation.state": {"dtype": "float32", "shape": [3], "names": None},
                "action": {"dtype": "float32", "shape": [4], "names": None},
                "timestamp": {"dtype": "float32", **scalar}, "frame_index": {"dtype": "int64", **scalar},
                "episode_index": {"dtype": "int64", **scalar}, "index": {"dtype": "int64", **scalar},
                "task_index": {"dtype": "int64", **scalar}}}
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))
    return root


@pytest.fixture(scope="module", params=sorted(ENCODERS))
def dataset(request, tmp_path_factory):
    return request.param, make_dataset(tmp_path_factory.mktemp(f"lerobot_{request.param}"), request.param)


@pytest.fixture(scope="module")
def av1_dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("lerobot_av1_base"), "av1")


def mutated(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "ds"
    shutil.copytree(src, dst)
    return dst


def edit_info(root: Path, fn) -> None:
    info = json.loads((root / "meta/info.json").read_text())
    fn(info)
    (root / "meta/info.json").write_text(json.dumps(info))


def test_every_frame_of_every_episode_reads_exactly(dataset):
    """Each codec, each episode (several per file, two files, two chunks; some start mid-GOP): every
    frame is the one the dataset puts there, within codec tolerance; actions, states, instructions equal."""
    codec, root = dataset
    ds = LeRobotV3(root)
    assert len(ds) == 5 and ds.video_keys == [KEY]
    starts = np.concatenate([[0], np.cumsum(LENGTHS)])
    for e in (4, 1, 0, 3, 2):  # out of order: no read depends on the one before
        ep = ds.episode(e, frames=None)
        n = LENGTHS[e]
        assert ep["rgb"].shape == (n, H, W, 3) and ep["rgb"].dtype == np.uint8
        assert [spelled(f) for f in ep["rgb"]] == list(range(starts[e], starts[e + 1]))
        truth = np.stack([pattern(k, 40 + 30 * e) for k in range(starts[e], starts[e + 1])]).astype(int)
        err = np.abs(ep["rgb"].astype(int) - truth)
        assert err.mean() < 8 and np.median(err) <= 5, (codec, e, err.mean())  # encoder versions differ
        assert err.mean() < np.abs(ep["rgb"][..., ::-1].astype(int) - truth).mean() / 4  # RGB order, not BGR
        state, action = episode_values(e, n)
        assert np.array_equal(ep["action"], action) and np.array_equal(ep["state"], state)
        assert ep["instruction"] == f"task {e % 2}"
        sub = ds.episode(e, frames=5)
        assert np.array_equal(sub["indices"], importers.downsample_indices(n, 5))
        assert np.array_equal(sub["rgb"], ep["rgb"][sub["indices"]])
        assert np.array_equal(sub["action"], action[sub["indices"]])


def test_the_fixture_starts_episodes_between_key_frames(av1_dataset):
    """What the exactness above rests on: episodes 1 and 2 of file-000 begin on frames that are not
    key frames, so a read that started decoding there (or at the nearest key frame after) would be wrong."""
    path = av1_dataset / f"videos/{KEY}/chunk-000/file-000.mp4"
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        keys = {round(float(p.pts * s.time_base) * FPS) for p in c.demux(s) if p.size and p.is_keyframe}
    assert keys == {0} and importers.video_info(path)["video.codec"] == "av1"
    assert importers.video_decoders()["av1"] in ("libdav1d", "libaom-av1")


def test_reads_the_frames_lerobots_readers_would(av1_dataset):
    """LeRobot looks frames up at from_timestamp + the frame's timestamp with a 1e-4 s tolerance
    (both its decoders): every frame of the fixture has a presentation time that close."""
    ds = LeRobotV3(av1_dataset)
    for e in range(5):
        row = ds.episodes[ds.episodes.episode_index == e].iloc[0]
        path = av1_dataset / ds.info["video_path"].format(video_key=KEY, chunk_index=row[f"videos/{KEY}/chunk_index"],
                                                         file_index=row[f"videos/{KEY}/file_index"])
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            pts = np.array([float(f.pts * s.time_base) for f in c.decode(s)])
        query = row[f"videos/{KEY}/from_timestamp"] + np.arange(LENGTHS[e], dtype=np.float32) / np.float32(FPS)
        assert np.abs(pts[None, :] - query[:, None]).min(1).max() < 1e-4


def test_an_undecodable_stream_is_reported_with_its_codec_and_the_fix(av1_dataset, tmp_path, monkeypatch):
    """A build whose only AV1 decoder is FFmpeg's hardware-only one (as OpenCV's is) reads no frames:
    the error names the file, the codec and the pip fix, not a short episode."""
    monkeypatch.setitem(importers.SOFTWARE_DECODERS, "av1", ("libaom-av1-not-here",))
    with pytest.raises(HarnessError, match=r"file-000\.mp4.*av1 video stream cannot be decoded.*pip install 'av>="):
        LeRobotV3(av1_dataset).episode(0)
    monkeypatch.undo()
    root = mutated(av1_dataset, tmp_path)
    (root / f"videos/{KEY}/chunk-001/file-000.mp4").write_bytes(os.urandom(4096))
    with pytest.raises(HarnessError, match=r"chunk-001/file-000\.mp4: not a readable video file"):
        LeRobotV3(root).episode(4)
    LeRobotV3(root).episode(0)  # the other files still read


def test_missing_frames_name_the_file_the_episode_and_the_fields(tmp_path):
    root = make_dataset(tmp_path / "short", "h264", drop_last=4)  # file-000 ends 4 frames early
    ds = LeRobotV3(root)
    ds.episode(1, frames=None)
    with pytest.raises(HarnessError, match=r"file-000\.mp4: 5 of the 9 frames of episode 2 \(9 frames from "
                                           r"videos/observation\.images\.front/from_timestamp 2\.9 to to_timestamp "
                                           r"3\.8 s in .*info\.json fps 10\)"):
        ds.episode(2, frames=None)


def test_templates_and_indices_that_point_nowhere_name_the_field_and_the_row(av1_dataset, tmp_path):
    root = mutated(av1_dataset, tmp_path)
    edit_info(root, lambda i: i.update(video_path="videos/{video_key}/chunk-{chunk_index:03d}/ep-{file_index:03d}.mp4"))
    with pytest.raises(HarnessError, match=r"chunk-000/ep-001\.mp4: no such file; info\.json's video_path .* episode 3 "
                                           r"\(videos/observation\.images\.front/chunk_index 0, .*file_index 1 in "
                                           r".*meta/episodes/chunk-000/file-001\.parquet\)"):
        LeRobotV3(root).episode(3)
    edit_info(root, lambda i: i.update(data_path="data/{chunk}/{file_index}.parquet"))
    with pytest.raises(HarnessError, match=r"data_path .* cannot be filled"):
        LeRobotV3(root).episode(0)
    edit_info(root, lambda i: i.update(data_path="data/chunk-{chunk_index:03d}/f-{file_index:03d}.parquet"))
    with pytest.raises(HarnessError, match=r"f-001\.parquet: no such file; info\.json's data_path .* episode 2 "
                                           r"\(data/chunk_index 0, data/file_index 1"):
        LeRobotV3(root).episode(2)


def test_info_and_episode_index_that_disagree_with_the_files_name_the_field(av1_dataset, tmp_path):
    root = mutated(av1_dataset, tmp_path)
    edit_info(root, lambda i: i["features"][KEY]["info"].update({"video.codec": "h264"}))
    with pytest.raises(HarnessError, match=r"info\.json: features\.observation\.images\.front\.info video\.codec "
                                           r"is 'h264' but .*file-000\.mp4 holds 'av1'"):
        LeRobotV3(root).episode(0)
    edit_info(root, lambda i: i["features"][KEY]["info"].update({"video.codec": "libsvtav1", "video.width": 64}))
    with pytest.raises(HarnessError, match=r"video\.width is 64 but .* is 32x32"):
        LeRobotV3(root).episode(0)
    edit_info(root, lambda i: (i["features"][KEY]["info"].update({"video.width": 32}), i.update(fps=20)))
    with pytest.raises(HarnessError, match=r"info\.json: fps is 20 but .*file-000\.mp4 runs at 10 fps"):
        LeRobotV3(root).episode(0)
    edit_info(root, lambda i: i.update(fps=FPS, total_episodes=6))
    with pytest.raises(HarnessError, match=r"total_episodes is 6 but meta/episodes .* has 5 rows"):
        LeRobotV3(root)
    edit_info(root, lambda i: i.update(total_episodes=5))
    meta = root / "meta/episodes/chunk-000/file-000.parquet"
    df = pd.read_parquet(meta)
    df.loc[df.episode_index == 1, "length"] = 18
    df.to_parquet(meta)
    with pytest.raises(HarnessError, match=r"data/chunk-000/file-000\.parquet: episode 1 has 17 frames but its row "
                                           r"in .*meta/episodes/chunk-000/file-000\.parquet says length 18"):
        LeRobotV3(root).episode(1)


def test_mp4v_decodes_as_opencv_decodes_it(tmp_path):
    """The training cache's demos are mp4v written by OpenCV; read through PyAV they give OpenCV's
    own decoded pixels, bit for bit (what the decoders trained on saw)."""
    import cv2

    rng = np.random.default_rng(0)
    frames = [np.clip(pattern(k, 90).astype(int) + rng.integers(-40, 40, (H, W, 3)), 0, 255).astype(np.uint8)
              for k in range(30)]
    path = str(tmp_path / "cv2.mp4")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
    for f in frames:
        writer.write(f[..., ::-1].copy())
    writer.release()
    cap, ref = cv2.VideoCapture(path), []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        ref.append(f[..., ::-1])
    cap.release()
    got = importers.read_video_frames(Path(path), np.arange(30) / FPS, FPS)
    assert len(ref) == 30 and np.array_equal(got, np.stack(ref))
    assert np.array_equal(importers.read_video_frames(Path(path), [1.3, 0.5], FPS), np.stack([ref[13], ref[5]]))


# --- record_demos at codec av1, on a stand-in task (a simulator would take minutes) ---------------------------


class _Blocks:
    """A task whose camera shows `pattern(seed * 64 + step)`; seed 1's expert fails."""

    name, simulator, robot, expert, regimes = "test/Blocks", "none", "panda", "stand-in", ("id",)
    instruction, camera = "spell the frame number", "front"

    def __init__(self, opts) -> None:
        assert opts.image_size == (H, W)
        self.spec = SimpleNamespace(control_dt=1 / FPS, proprio_dim=3, action_dim=4, control="joint_delta")

    def close(self) -> None:
        pass


class _Run:
    """What record_demos takes from an expert rollout: its steps (iterated), success and policy."""

    def __init__(self, steps, success: bool) -> None:
        self.steps, self.success, self.policy = steps, success, SimpleNamespace(episode_info=lambda: {})

    def __iter__(self):
        return iter(self.steps)


def _rollout(task, seed) -> _Run:
    cam = SimpleNamespace(intrinsics=np.array([[20.0, 0, 16], [0, 20.0, 16], [0, 0, 1]]), cam2world=np.eye(4))
    steps = []
    for i in range(9 + 3 * seed):
        obs = SimpleNamespace(rgb=pattern(seed * 64 + i, 50 + 20 * seed), proprio=np.full(3, seed + i / 10, np.float32),
                              depth=np.full((H, W), 1.0 + i / 100, np.float32), robot_mask=np.zeros((H, W), bool),
                              camera=cam)
        steps.append(SimpleNamespace(obs=obs, action=np.arange(4, dtype=np.float32) * (seed + i),
                                     result=SimpleNamespace(obs=obs)))
    return _Run(steps, success=seed != 1)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    import tasks.chunks
    import tasks.control
    from tasks.demos import DemoConfig, record_demos

    mp = pytest.MonkeyPatch()
    mp.setattr(tasks.chunks, "expert_rollout", _rollout)
    mp.setattr(tasks.control, "ee_converter",
               lambda task: SimpleNamespace(from_native=lambda a, obs: np.r_[a[:3], 0, 0, 0, a[3]].astype(np.float32)))
    out = tmp_path_factory.mktemp("recorded") / "demos"
    try:
        result = record_demos(DemoConfig(task="test/Blocks", n=3, image_size=(H, W), codec="av1"), _Blocks, out,
                              progress=lambda m: None)
    finally:
        mp.undo()
    return out, result


def test_record_demos_av1_reads_back_frame_exact(recorded):
    from tasks.demos import read_episode

    root, result = recorded
    assert result == {**result, "episodes": 3, "failures": 1, "frames": 9 + 15 + 18}
    ds = LeRobotV3(root)
    assert list(ds.episodes["seed"]) == [0, 2, 3]
    for e, seed in enumerate((0, 2, 3)):
        ep = read_episode(root, e, frames=None)
        n = 9 + 3 * seed  # episode 1 starts on frame 9: mid-GOP (LeRobot's key frame every 2)
        assert [spelled(f) for f in ep["rgb"]] == [seed * 64 + i for i in range(n)]
        truth = np.stack([pattern(seed * 64 + i, 50 + 20 * seed) for i in range(n)]).astype(int)
        assert np.abs(ep["rgb"].astype(int) - truth).mean() < 8
        assert np.allclose(ep["action"], [np.arange(4) * (seed + i) for i in range(n)])
        assert ep["instruction"] == _Blocks.instruction and ep["xyz"].shape == (n, H, W, 3)


def test_record_demos_av1_writes_lerobots_info_and_stats(recorded):
    root, _ = recorded
    info = json.loads((root / "meta/info.json").read_text())
    key = "observation.images.front"
    assert info["codebase_version"] == "v3.0" and info["fps"] == FPS and info["total_episodes"] == 3
    assert info["features"][key]["info"] == {"video.height": H, "video.width": W, "video.codec": "av1",
                                             "video.pix_fmt": "yuv420p", "video.is_depth_map": False,
                                             "video.fps": FPS, "video.channels": 3, "has_audio": False}
    path = root / info["video_path"].format(video_key=key, chunk_index=0, file_index=0)
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        assert s.codec_context.codec.canonical_name == "av1" and s.codec_context.pix_fmt == "yuv420p"
        assert s.average_rate == FPS  # torchcodec's approximate mode looks frames up at round(t * average_fps)
        pts = [float(f.pts * s.time_base) for f in c.decode(s)]
    assert np.allclose(pts, np.arange(42) / FPS, atol=1e-6)  # LeRobot's 1e-4 s lookups land
    stats = json.loads((root / "meta/stats.json").read_text())
    features = {k for k, f in info["features"].items() if f["dtype"] != "string"}
    assert set(stats) == features and all(set(s) == STAT_KEYS for s in stats.values())
    img = {k: np.array(v) for k, v in stats[key].items()}
    assert all(v.shape == (3, 1, 1) for k, v in img.items() if k != "count") and img["count"].tolist() == [42]
    frames = np.stack([pattern(s * 64 + i, 50 + 20 * s) for s in (0, 2, 3) for i in range(9 + 3 * s)]) / 255.0
    pixels = frames.reshape(-1, 3)
    assert np.allclose(img["mean"].ravel(), pixels.mean(0), atol=1e-6)
    assert np.allclose(img["std"].ravel(), pixels.std(0), atol=1e-4)  # float32 moments, as LeRobot
    assert np.allclose(img["min"].ravel(), pixels.min(0), atol=1e-6)
    assert np.allclose(img["max"].ravel(), pixels.max(0), atol=1e-6)
    data = pd.read_parquet(root / info["data_path"].format(chunk_index=0, file_index=0))
    action = np.array(data["action"].tolist(), np.float32)
    st = {k: np.array(v) for k, v in stats["action"].items()}
    assert st["mean"].shape == (4,) and st["count"].tolist() == [42]
    assert np.allclose(st["mean"], action.mean(0), atol=1e-5) and np.allclose(st["std"], action.std(0), atol=1e-4)
    assert np.array(stats["timestamp"]["mean"]).shape == (1,)
    # quantiles: count-weighted over episodes, as LeRobot aggregates them
    eps = pd.read_parquet(root / "meta/episodes/chunk-000/file-000.parquet")
    counts = np.array([c[0] for c in eps["stats/action/count"]])
    q50 = np.stack([np.array(q, float) for q in eps["stats/action/q50"]])
    assert np.allclose(st["q50"], (q50 * counts[:, None]).sum(0) / counts.sum())
    for e in range(3):  # an episode's quantiles: read off a 5000-bin histogram, within a bin of the sample's
        a = action[data["episode_index"] == e].astype(float)
        bin_width = (a.max(0) - a.min(0)) / 5000 + 1e-9
        for q in ("q01", "q10", "q50", "q90", "q99"):
            exact = np.quantile(a, int(q[1:]) / 100, axis=0, method="inverted_cdf")
            got = np.array(eps[f"stats/action/{q}"].iloc[e], float)
            assert np.all(np.abs(got - exact) <= bin_width), (q, got, exact)
    assert {f"stats/{key}/mean", "stats/observation.state/std", "stats/index/max"} <= set(eps.columns)


def test_the_demos_command_records_av1_unless_told(tmp_path):
    from harness.cli import build_parser

    p = build_parser()
    assert p.parse_args(["demos", "--task", "x", "--out", "y"]).codec == "av1"
    assert p.parse_args(["demos", "--task", "x", "--out", "y", "--codec", "mp4v"]).codec == "mp4v"
    from tasks.demos import DemoConfig

    assert DemoConfig(task="x").codec == "mp4v"  # the training cache's demos keep their frames
