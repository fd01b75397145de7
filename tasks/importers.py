"""Readers for the data the paper used, for users who have it: LeRobot v3 datasets (DROID and
BridgeData V2 are published in that layout, and a lab's own LeRobot recordings reach the harness so)
and robomimic HDF5 (RoboCasa's demos). Both give the same episode dict: rgb (T,H,W,3) uint8, state,
action, instruction, and depth / cameras where the source has them; `frames=49` downsamples
uniformly, as the paper does.

LeRobot's videos are decoded with PyAV, whose wheels ship an FFmpeg with the decoders of every codec
LeRobot writes or the public conversions use: AV1 (dav1d; LeRobot's default, SVT-AV1 encoded), H.264,
HEVC and MPEG-4 part 2 (mp4v). A v3 video file holds many episodes back to back; an episode's frames
are the ones whose presentation times are nearest `videos/<key>/from_timestamp` + its frames'
`timestamp`s, found by seeking to the key frame at or before the first of them and decoding forward,
so the read is exact whatever the key-frame spacing.
"""

from __future__ import annotations

import json
import math
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from harness.core.api import PAPER_FRAMES
from harness.core.errors import HarnessError


def downsample_indices(length: int, frames: int = PAPER_FRAMES) -> np.ndarray:
    """`frames` indices spread uniformly over an episode, first and last included."""
    return np.round(np.linspace(0, length - 1, frames)).astype(int)


# The PyAV range pyproject.toml pins. Its wheels' FFmpeg decodes AV1 (libdav1d), H.264, HEVC and mpeg4,
# and encodes AV1 (libsvtav1), H.264 (libx264) and mpeg4: the fix for a video this reader cannot decode.
AV_REQUIREMENT = "av>=15,<19"

# Names an info.json, a container tag or an encoder gives a codec -> FFmpeg's canonical name (the one
# LeRobot writes as video.codec, from the stream's codec.canonical_name).
CODEC_ALIASES = {"mp4v": "mpeg4", "xvid": "mpeg4", "libsvtav1": "av1", "libaom-av1": "av1", "libdav1d": "av1",
                 "av01": "av1", "avc1": "h264", "avc": "h264", "libx264": "h264", "h265": "hevc",
                 "hvc1": "hevc", "hev1": "hevc", "libx265": "hevc"}

# The software decoders of the codecs LeRobot writes or the public conversions use, preferred first.
# FFmpeg's own "av1" decoder is not one: it decodes only through a hardware accelerator, so an FFmpeg
# without dav1d (OpenCV's, for one) reads an AV1 stream as no frames at all.
SOFTWARE_DECODERS = {"av1": ("libdav1d", "libaom-av1"), "h264": ("h264",), "hevc": ("hevc",), "mpeg4": ("mpeg4",)}


def canonical_codec(name: str | None) -> str | None:
    """FFmpeg's canonical name of a codec named as info.json, a container or an encoder may name it."""
    if name is None:
        return None
    name = str(name).lower()
    return CODEC_ALIASES.get(name, name)


def _import_av():
    try:
        import av
    except ImportError as e:  # pragma: no cover - a dependency of the project
        raise HarnessError(f"reading LeRobot videos needs PyAV ({e}): pip install '{AV_REQUIREMENT}'") from None
    return av


def _av_build() -> str:
    av = _import_av()
    ffmpeg = getattr(av, "ffmpeg_version_info", None) or ".".join(map(str, av.library_versions["libavcodec"]))
    return f"PyAV {av.__version__}, FFmpeg {ffmpeg}"


def video_decoders() -> dict[str, str | None]:
    """The software decoder this PyAV build has for each codec LeRobot writes (None: it has none)."""
    av = _import_av()
    out = {}
    for codec, names in SOFTWARE_DECODERS.items():
        out[codec] = None
        for name in names:
            try:
                av.codec.Codec(name, "r")
            except Exception:  # noqa: BLE001 - not in this build
                continue
            out[codec] = name
            break
    return out


def _undecodable(path, codec, decoder, why: str) -> HarnessError:
    return HarnessError(
        f"{path}: its {codec or 'unknown'} video stream cannot be decoded here ({why}; {_av_build()}, decoder "
        f"{decoder or 'none'}). LeRobot datasets hold AV1 (its default), H.264, HEVC or mpeg4 video; the fix: "
        f"pip install '{AV_REQUIREMENT}' (its wheels ship an FFmpeg with dav1d for AV1 and the H.264, HEVC and "
        f"mpeg4 decoders)")


class _Video:
    """One video file open for reading: its first video stream, checked for a software decoder."""

    def __init__(self, path: Path, declared_codec: str | None = None) -> None:
        av = _import_av()
        self.path = Path(path)
        if not self.path.is_file():
            raise HarnessError(f"{self.path}: no such video file")
        try:
            self.container = av.open(str(self.path))
        except (av.error.FFmpegError, OSError, ValueError) as e:
            raise HarnessError(f"{self.path}: not a readable video file ({e})") from None
        try:
            if not self.container.streams.video:
                raise HarnessError(f"{self.path}: holds no video stream")
            self.stream = self.container.streams.video[0]
            ctx = self.stream.codec_context
            self.decoder = ctx.name if ctx is not None else None
            self.codec = canonical_codec(ctx.codec.canonical_name if ctx is not None else declared_codec)
            if ctx is None:
                raise _undecodable(self.path, self.codec, None, "this FFmpeg has no decoder for the stream's codec")
            if self.codec in SOFTWARE_DECODERS and self.decoder not in SOFTWARE_DECODERS[self.codec]:
                raise _undecodable(self.path, self.codec, self.decoder,
                                   f"no software {self.codec} decoder ({' or '.join(SOFTWARE_DECODERS[self.codec])}) "
                                   f"in this FFmpeg; FFmpeg's own av1 decoder needs a hardware accelerator")
        except BaseException:
            self.container.close()
            raise
        self.time_base = self.stream.time_base
        self.width, self.height = int(ctx.width), int(ctx.height)
        rate = self.stream.average_rate or self.stream.base_rate
        self.fps = float(rate) if rate else None

    def close(self) -> None:
        self.container.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def info(self) -> dict:
        """The stream as LeRobot's info.json describes a video feature (its `info` fields)."""
        return {"video.height": self.height, "video.width": self.width, "video.codec": self.codec,
                "video.pix_fmt": self.stream.codec_context.pix_fmt, "video.fps": self.fps,
                "frames": int(self.stream.frames or 0),
                "duration_s": float(self.stream.duration * self.time_base) if self.stream.duration else None}

    def _decode_from(self, seek_s: float | None, times: np.ndarray, tol: float, want: list, err: np.ndarray):
        """Decode from the key frame at or before `seek_s` (None: the file's start) to past times[-1];
        keep, for each time, the nearest frame within `tol`. Returns the first decoded frame's time."""
        av = _import_av()
        if seek_s is None:
            self.container.seek(0, stream=self.stream, backward=True, any_frame=False)
        else:
            self.container.seek(int(math.floor(seek_s / self.time_base)), stream=self.stream, backward=True,
                                any_frame=False)
        first = None
        try:
            for frame in self.container.decode(self.stream):
                if frame.pts is None:
                    continue
                t = float(frame.pts * self.time_base)
                if first is None:
                    first = t
                if t > times[-1] + tol:
                    break
                j = int(np.searchsorted(times, t))
                for k in (j - 1, j):
                    if 0 <= k < len(times):
                        d = abs(t - times[k])
                        if d < tol and d < err[k]:
                            want[k] = frame.to_ndarray(format="rgb24")
                            err[k] = d
        except av.error.FFmpegError as e:
            raise _undecodable(self.path, self.codec, self.decoder, f"decoding failed: {e}") from None
        return first

    def frames_at(self, times, fps: float, context: str = "") -> np.ndarray:
        """The frames whose presentation times (pts x time_base, seconds on the file's own clock) are
        nearest `times`, each within half a frame at `fps`; (N, H, W, 3) uint8 RGB in the order given.
        Decodes from the key frame at or before the first time, so any key-frame spacing reads exactly."""
        times = np.asarray(times, float).reshape(-1)
        if times.size == 0:
            return np.zeros((0, self.height, self.width, 3), np.uint8)
        ts, back_to = np.unique(times, return_inverse=True)  # ascending, each time once
        tol = 0.5 / fps
        want: list = [None] * len(ts)
        err = np.full(len(ts), np.inf)
        back = 0.0
        while True:
            seek = ts[0] - tol - back
            first = self._decode_from(None if seek <= 0 else seek, ts, tol, want, err)
            # A demuxer whose index put the seek past the first wanted frame (a key frame whose
            # presentation comes after it): go back further, to the file's start at the latest.
            if seek <= 0 or first is None or first <= ts[0] + tol or all(w is not None for w in want):
                break
            back = max(1.0, 2 * back)
        if first is None and self.stream.frames:
            raise _undecodable(self.path, self.codec, self.decoder, "the stream decoded to no frames")
        missing = [i for i, w in enumerate(want) if w is None]
        if missing:
            got = [t for t, w in zip(ts, want) if w is not None]
            more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
            raise HarnessError(
                f"{self.path}: {len(ts) - len(missing)} of the {len(ts)} frames{context} are in the file: none "
                f"within half a frame of {ts[missing[0]]:.4f} s{more}"
                + (f"; it has frames from {min(got):.4f} s to {max(got):.4f} s of that range" if got else "")
                + f"; the stream holds {self.stream.frames or '?'} frames at {self.fps or '?'} fps"
                + (f", {float(self.stream.duration * self.time_base):.3f} s" if self.stream.duration else ""))
        for w in want:
            if w.shape != (self.height, self.width, 3):
                raise HarnessError(f"{self.path}: frames of {w.shape[1]}x{w.shape[0]} in a "
                                   f"{self.width}x{self.height} stream")
        return np.stack(want)[back_to.reshape(-1)]


def video_info(path: Path) -> dict:
    """A video file's stream as LeRobot describes it (video.height, video.width, video.codec,
    video.pix_fmt, video.fps) plus its frames and duration."""
    with _Video(path) as v:
        return v.info()


def read_video_frames(path: Path, times, fps: float) -> np.ndarray:
    """The frames of a video file nearest `times` (seconds), each within half a frame at `fps`."""
    with _Video(path) as v:
        return v.frames_at(times, fps)


def inside_dataset(root: Path, rel: str, field: str, info_path: Path) -> Path:
    """`rel` (filled from an info.json template) as a file of the dataset at `root`; refused when it is
    absolute or climbs out (a dataset from elsewhere must not make the harness read other files)."""
    path = Path(root) / rel
    if Path(rel).is_absolute() or not path.resolve().is_relative_to(Path(root).resolve()):
        raise HarnessError(f"{info_path}: {field} {rel!r} leads outside the dataset folder {root}; a template "
                           "names files below it (data/..., videos/...)")
    return path


def read_info(path: Path) -> dict:
    """meta/info.json, its fields checked for the types the reader relies on (a dataset from elsewhere is
    untrusted input: a wrong type is named here, not met as a TypeError deep inside)."""
    try:
        info = json.loads(Path(path).read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as e:  # JSONDecodeError is a ValueError
        raise HarnessError(f"{path}: not JSON ({'nested too deeply' if isinstance(e, RecursionError) else e})") from None
    except OSError as e:
        raise HarnessError(f"{path}: cannot be read ({e.strerror or e})") from None
    if not isinstance(info, dict):
        raise HarnessError(f"{path}: a JSON object expected, got {type(info).__name__}")
    version = info.get("codebase_version", "")
    if not isinstance(version, str) or not version.startswith("v3"):
        raise HarnessError(f"{path}: codebase_version {version!r:.80}; this reader takes LeRobot v3 "
                           "(convert v2 datasets with LeRobot's own v2-to-v3 script)")
    for field in ("fps", "features", "data_path"):
        if field not in info:
            raise HarnessError(f"{path}: no '{field}' field (LeRobot v3 info.json has it)")

    def bad(field: str, expected: str, got) -> HarnessError:
        return HarnessError(f"{path}: '{field}' should be {expected}, got {got!r:.80}")

    def number(x) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    if not number(info["fps"]) or info["fps"] <= 0:
        raise bad("fps", "a positive number of frames per second", info["fps"])
    for field in ("data_path", "video_path"):
        if field in info and info[field] is not None and not isinstance(info[field], str):
            raise bad(field, "a path template (a string)", info[field])
    total = info.get("total_episodes")
    if total is not None and (isinstance(total, bool) or not isinstance(total, int) or total < 0):
        raise bad("total_episodes", "a non-negative integer", total)
    features = info["features"]
    if not isinstance(features, dict) or not all(isinstance(f, dict) for f in features.values()):
        raise bad("features", "a mapping of feature names to {dtype, shape, ...}", features)
    for key, feat in features.items():
        if "shape" in feat and feat["shape"] is not None and (
                not isinstance(feat["shape"], list)
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in feat["shape"])):
            raise bad(f"features.{key}.shape", "a list of integers", feat["shape"])
        if feat.get("names") is not None and not isinstance(feat["names"], (list, dict)):
            raise bad(f"features.{key}.names", "a list of names", feat["names"])
        vinfo = feat.get("info")
        if vinfo is not None and not isinstance(vinfo, dict):
            raise bad(f"features.{key}.info", "a mapping", vinfo)
        for field in ("video.height", "video.width", "video.fps"):
            if vinfo and vinfo.get(field) is not None and not number(vinfo[field]):
                raise bad(f"features.{key}.info.{field}", "a number", vinfo[field])
        if vinfo and vinfo.get("video.codec") is not None and not isinstance(vinfo["video.codec"], str):
            raise bad(f"features.{key}.info.video.codec", "a codec name", vinfo["video.codec"])
    return info


def read_parquet(path: Path):
    """A parquet file of the dataset; a damaged one is named, not met as an Arrow error."""
    import pandas as pd

    try:
        return pd.read_parquet(path)
    except OSError as e:
        raise HarnessError(f"{path}: cannot be read as parquet ({e}); the dataset is damaged or incomplete") from None
    except Exception as e:  # noqa: BLE001 -- pyarrow raises its own types (ArrowInvalid, ArrowTypeError, ...)
        raise HarnessError(f"{path}: not a readable parquet file ({type(e).__name__}: {e})") from None


@contextmanager
def reading(what: str):
    """The boundary of a reader of untrusted files: a column of the wrong type, a damaged video or array
    file surfaces as a HarnessError naming what was being read, with the cause."""
    try:
        yield
    except HarnessError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, OSError, EOFError, RecursionError,
            zipfile.BadZipFile) as e:  # BadZipFile: a damaged .npz
        raise HarnessError(f"{what} cannot be read: {type(e).__name__}: {str(e)[:300]}; the dataset's files do not "
                           "match its meta/info.json (LeRobot v3 layout)") from None


class LeRobotV3:
    """A LeRobot v3 dataset folder, read through its own meta/info.json path templates: several files
    per chunk, several episodes per file, videos in any codec PyAV decodes (see the module doc)."""

    def __init__(self, root: Path) -> None:
        import pandas as pd

        self.root = Path(root)
        self.info_path = self.root / "meta" / "info.json"
        if not self.info_path.is_file():
            raise HarnessError(f"{self.root}: no meta/info.json; is this a LeRobot dataset folder?")
        self.info = read_info(self.info_path)
        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise HarnessError(f"{self.root}: no meta/episodes/chunk-*/file-*.parquet")
        tables = [read_parquet(f) for f in files]
        try:
            self.episodes = pd.concat(tables, ignore_index=True)
        except (ValueError, TypeError) as e:
            raise HarnessError(f"{self.root}: the meta/episodes files do not fit together ({e})") from None
        self._episode_files = [f for f, t in zip(files, tables) for _ in range(len(t))]
        self.fps = float(self.info["fps"])
        self.video_keys = [k for k, f in self.info["features"].items() if f.get("dtype") == "video"]
        if self.video_keys and not self.info.get("video_path"):
            raise HarnessError(f"{self.info_path}: video features {self.video_keys} but no 'video_path' template")
        total = self.info.get("total_episodes")
        if total is not None and total != len(self.episodes):
            raise HarnessError(f"{self.info_path}: total_episodes is {total} but meta/episodes ({len(files)} "
                               f"file(s), {files[0].relative_to(self.root)} ...) has {len(self.episodes)} rows")
        if "episode_index" not in self.episodes.columns:
            raise HarnessError(f"{files[0]}: no 'episode_index' column")
        self._checked: dict = {}
        self._data: dict = {}

    def __len__(self) -> int:
        return len(self.episodes)

    def _row(self, episode: int):
        pos = np.flatnonzero(self.episodes["episode_index"].to_numpy() == episode)
        if pos.size == 0:
            raise HarnessError(f"{self.root}: no episode {episode} (it has {len(self)})")
        return self.episodes.iloc[pos[0]], self._episode_files[pos[0]]

    def _field(self, row, src: Path, column: str):
        if column not in row.index:
            raise HarnessError(f"{src}: no '{column}' column (episode {int(row['episode_index'])}'s row needs it)")
        return row[column]

    def _path(self, template_field: str, row, src: Path, prefix: str, **extra) -> Path:
        """The file an episode row names through info.json's `template_field` path template."""
        template = self.info.get(template_field)
        chunk = int(self._field(row, src, f"{prefix}/chunk_index"))
        file = int(self._field(row, src, f"{prefix}/file_index"))
        try:
            rel = str(template).format(chunk_index=chunk, file_index=file, **extra)
        except (KeyError, IndexError, ValueError) as e:
            raise HarnessError(f"{self.info_path}: {template_field} {template!r} cannot be filled ({e!r}); a v3 "
                               f"template takes chunk_index, file_index{' and video_key' if extra else ''}") from None
        path = inside_dataset(self.root, rel, template_field, self.info_path)
        if not path.is_file():
            raise HarnessError(
                f"{path}: no such file; {self.info_path.name}'s {template_field} {template!r} names it for episode "
                f"{int(row['episode_index'])} ({prefix}/chunk_index {chunk}, {prefix}/file_index {file} in {src})")
        return path

    def _check_video(self, key: str, video: _Video) -> None:
        """info.json's description of video feature `key` against the file's stream, once per file."""
        if (key, video.path) in self._checked:
            return
        feat = self.info["features"][key]
        vinfo = feat.get("info") or {}
        where = f"{self.info_path}: features.{key}"
        declared = canonical_codec(vinfo.get("video.codec"))
        if declared is not None and declared != video.codec:
            raise HarnessError(f"{where}.info video.codec is {vinfo['video.codec']!r} but {video.path} holds "
                               f"{video.codec!r} video")
        for field, actual in (("video.height", video.height), ("video.width", video.width)):
            if field in vinfo and int(vinfo[field]) != actual:
                raise HarnessError(f"{where}.info {field} is {vinfo[field]} but {video.path} is "
                                   f"{video.width}x{video.height}")
        shape = feat.get("shape")
        if shape is not None and len(shape) == 3:
            names = feat.get("names") or ["height", "width", "channels"]
            dims = dict(zip(names, shape))
            hw = (dims.get("height", shape[0]), dims.get("width", shape[1]))
            if tuple(int(x) for x in hw) != (video.height, video.width):
                raise HarnessError(f"{where} shape {list(shape)} ({names}) but {video.path} is "
                                   f"{video.width}x{video.height}")
        for field, declared_fps in (("fps", self.info["fps"]), (f"features.{key}.info video.fps",
                                                                vinfo.get("video.fps"))):
            if declared_fps is not None and video.fps and video.stream.frames and video.stream.frames > 1 \
                    and abs(float(declared_fps) - video.fps) > 0.01 * video.fps:
                raise HarnessError(f"{self.info_path}: {field} is {declared_fps} but {video.path} runs at "
                                   f"{video.fps:g} fps")
        self._checked[(key, video.path)] = True

    def _frames(self, episode: int, row, src: Path):
        import pandas as pd

        data_file = self._path("data_path", row, src, "data")
        if data_file not in self._data:
            self._data = {data_file: read_parquet(data_file)}  # the last file read: episodes come in order
        data = self._data[data_file]
        if "episode_index" not in data.columns:
            raise HarnessError(f"{data_file}: no 'episode_index' column")
        d = data[data["episode_index"] == episode]
        d = d.sort_values("frame_index" if "frame_index" in d.columns else "index" if "index" in d.columns
                          else "timestamp")
        length = int(self._field(row, src, "length"))
        if len(d) != length:
            raise HarnessError(f"{data_file}: episode {episode} has {len(d)} frames but its row in {src} says "
                               f"length {length}")
        if "index" in d.columns and "dataset_from_index" in row.index and length:
            lo, hi = int(row["dataset_from_index"]), int(row["dataset_to_index"])
            idx = d["index"].to_numpy()
            if idx[0] != lo or idx[-1] != hi - 1:
                raise HarnessError(f"{data_file}: episode {episode}'s frames have index {idx[0]}..{idx[-1]} but its "
                                   f"row in {src} says dataset_from_index {lo}, dataset_to_index {hi}")
        return d, length

    def episode(self, episode: int, frames: int | None = PAPER_FRAMES, video_key: str | None = None) -> dict:
        """Episode `episode`: rgb (T,H,W,3) uint8 of `video_key` (default: the first video feature),
        state, action, instruction, indices; `frames` of them spread uniformly (None: every frame)."""
        with reading(f"{self.root}: episode {episode}"):
            return self._episode(episode, frames, video_key)

    def _episode(self, episode: int, frames: int | None, video_key: str | None) -> dict:
        row, src = self._row(episode)
        d, length = self._frames(episode, row, src)
        sel = np.arange(length) if frames is None else downsample_indices(length, frames)
        if "action" not in d.columns:
            raise HarnessError(f"{self._path('data_path', row, src, 'data')}: no 'action' column")
        out = {"action": np.array(d["action"].tolist(), np.float32)[sel]}
        if "observation.state" in d.columns:
            out["state"] = np.array(d["observation.state"].tolist(), np.float32)[sel]
        out["instruction"] = self._instruction(row, d)
        key = video_key or (self.video_keys[0] if self.video_keys else None)
        if key:
            if key not in self.video_keys:
                raise HarnessError(f"{self.info_path}: no video feature {key!r} (it has {self.video_keys})")
            path = self._path("video_path", row, src, f"videos/{key}", video_key=key)
            t0 = float(self._field(row, src, f"videos/{key}/from_timestamp"))
            ts = d["timestamp"].to_numpy(np.float64) if "timestamp" in d.columns else np.arange(length) / self.fps
            declared = (self.info["features"][key].get("info") or {}).get("video.codec")
            with _Video(path, declared) as video:
                self._check_video(key, video)
                to = row.get(f"videos/{key}/to_timestamp")
                out["rgb"] = video.frames_at(
                    t0 + ts[sel], self.fps,
                    context=f" of episode {episode} ({length} frames from videos/{key}/from_timestamp {t0:g}"
                            + (f" to to_timestamp {float(to):g}" if to is not None else "")
                            + f" s in {src.relative_to(self.root)}, info.json fps {self.info['fps']})")
        out["indices"] = sel
        return out

    def _instruction(self, row, d) -> str:
        import pandas as pd

        if "tasks" in row.index and row["tasks"] is not None and len(row["tasks"]):
            return str(list(row["tasks"])[0])
        tasks_file = self.root / "meta" / "tasks.parquet"
        if "task_index" in d.columns and len(d) and tasks_file.is_file():
            tasks = read_parquet(tasks_file)
            hit = tasks.index[tasks["task_index"] == int(d["task_index"].iloc[0])]
            if len(hit):
                return str(hit[0])
        return ""

def read_robomimic(path: Path, camera: str = "agentview", frames: int | None = PAPER_FRAMES) -> list[dict]:
    """Episodes of a robomimic HDF5 file (data/demo_<i>/{obs,actions,states}, env_args in data.attrs)."""
    import h5py

    path = Path(path)
    eps = []
    with h5py.File(path, "r") as f:
        if "data" not in f:
            raise HarnessError(f"{path}: no 'data' group; is this a robomimic HDF5 file?")
        env_args = json.loads(f["data"].attrs.get("env_args", "{}"))
        names = sorted(f["data"].keys(), key=lambda n: int(n.split("_")[-1]))
        for name in names:
            g = f["data"][name]
            obs = g["obs"]
            if f"{camera}_image" not in obs:
                raise HarnessError(f"{path}: {name}/obs has no '{camera}_image' (has {sorted(obs.keys())})")
            length = int(g["actions"].shape[0])
            sel = np.arange(length) if frames is None else downsample_indices(length, frames)
            ep = {"rgb": np.asarray(obs[f"{camera}_image"])[sel], "action": np.asarray(g["actions"])[sel],
                  "state": np.concatenate([np.asarray(obs[k]).reshape(length, -1) for k in
                                           ("robot0_joint_pos", "robot0_eef_pos", "robot0_eef_quat",
                                            "robot0_gripper_qpos") if k in obs], axis=1)[sel],
                  "instruction": g.attrs.get("lang", env_args.get("env_kwargs", {}).get("lang", "")),
                  "env_name": env_args.get("env_name"), "indices": sel, "demo": name}
            if f"{camera}_depth" in obs:
                ep["depth"] = np.asarray(obs[f"{camera}_depth"])[sel]
            eps.append(ep)
    return eps
