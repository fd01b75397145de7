"""The frames `harness report` shows of a recorded episode, read from its rerun recording
(`RUN/artifacts/recordings/<unit_id>.rrd`, harness/recording.py) through rerun's dataframe API: the first
observed frame, a few predicted RGB frames beside the recorded ones (truth/rgb, in world-model episodes),
and the end-effector paths (the chunk, the path read off the prediction, the executed one)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.recording import FRAME_TIMELINE, read_recording

# rerun's ColorModel and ChannelDatatype codes (rerun-sdk 0.23) of the images this harness writes
_L, _RGB, _RGBA, _BGR, _BGRA = 1, 2, 3, 4, 5
_U8 = 6
PATHS = {"executed": "executed/ee_path", "predicted": "predicted/ee_path", "chunk": "chunk/ee_path"}


@dataclass
class EpisodeFrames:
    path: Path
    meta: dict
    frames: int  # steps on the recording's frame timeline
    first: np.ndarray | None = None
    predicted: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (frame step, RGB) for the sampled steps
    truth: list[tuple[int, np.ndarray]] = field(default_factory=list)
    paths: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N, 3)
    notes: list[str] = field(default_factory=list)


def _image(buffer, fmt: dict) -> np.ndarray | None:
    """One ImageBuffer cell (its bytes) with its ImageFormat as (H, W, 3) uint8; None for a kind not shown."""
    if not isinstance(fmt, dict) or fmt.get("channel_datatype") != _U8:
        return None
    w, h, model = fmt.get("width"), fmt.get("height"), fmt.get("color_model")
    channels = {_L: 1, _RGB: 3, _RGBA: 4, _BGR: 3, _BGRA: 4}.get(model)
    if not (isinstance(w, int) and isinstance(h, int)) or channels is None or w <= 0 or h <= 0:
        return None
    a = np.asarray(buffer, dtype=np.uint8)
    if a.size != w * h * channels:
        return None
    a = a.reshape(h, w, channels)
    if model == _L:
        return np.repeat(a, 3, axis=2)
    a = a[..., :3]
    return a[..., ::-1].copy() if model in (_BGR, _BGRA) else a


def _cells(table, entity: str, component: str) -> list:
    name = f"/{entity}:{component}"
    if name not in table.column_names:
        return []
    return list(table.column(name).combine_chunks())


def _images_at(recording, entity: str, want: int, at: list[int] | None = None) -> list[tuple[int, np.ndarray]]:
    """Up to `want` frames of an image entity, evenly spread over the steps it has data at; given `at`, the
    frames at those steps where it has them (the truth frames beside the predicted ones)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rerun warns (and returns nothing) for an entity without that timeline
        table = recording.view(index=FRAME_TIMELINE, contents=f"/{entity}").select().read_all()
    if not table.num_rows:
        return []
    steps = table.column(FRAME_TIMELINE).to_pylist()
    bufs, fmts = _cells(table, entity, "ImageBuffer"), _cells(table, entity, "ImageFormat")
    rows = [i for i in range(table.num_rows) if bufs[i].is_valid and fmts[i].is_valid]
    if not rows:
        return []
    if at is not None and any(steps[i] in at for i in rows):
        pick = [i for i in rows if steps[i] in at][:want]
    else:
        pick = sorted({rows[int(round(k))] for k in np.linspace(0, len(rows) - 1, min(want, len(rows)))})
    out = []
    for i in pick:
        img = _image(bufs[i].values[0].values.to_numpy(zero_copy_only=False), fmts[i].values[0].as_py())
        if img is not None:
            out.append((int(steps[i]), img))
    return out


def read_episode_frames(path: Path, frames: int = 8) -> EpisodeFrames:
    """What the report's strip shows of one recording; RecordingError for a file rerun cannot read."""
    from rerun import dataframe as rdf

    path = Path(path)
    info = read_recording(path)  # RecordingError naming the file, for anything but a rerun recording
    ents = info["entities"]
    out = EpisodeFrames(path=path, meta=info["meta"], frames=info["frames"])
    try:
        recording = rdf.load_recording(path)
        static = [e for e in ("first_frame", *PATHS.values()) if e in ents]
        if static:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                table = recording.view(index=FRAME_TIMELINE, contents=" ".join(f"/{e}" for e in static)
                                       ).select_static().read_all()
            if table.num_rows:
                if "first_frame" in ents:
                    bufs = _cells(table, "first_frame", "ImageBuffer")
                    fmts = _cells(table, "first_frame", "ImageFormat")
                    if bufs and bufs[0].is_valid and fmts and fmts[0].is_valid:
                        out.first = _image(bufs[0].values[0].values.to_numpy(zero_copy_only=False),
                                           fmts[0].values[0].as_py())
                for name, ent in PATHS.items():
                    cells = _cells(table, ent, "LineStrip3D")
                    if cells and cells[0].is_valid and len(cells[0].values):
                        strip = cells[0].values[0]
                        pts = np.asarray(strip.values.flatten().to_numpy(zero_copy_only=False), dtype=np.float32)
                        if pts.size and pts.size % 3 == 0:
                            out.paths[name] = pts.reshape(-1, 3)
        if "predicted/rgb" in ents:
            out.predicted = _images_at(recording, "predicted/rgb", frames)
        if "truth/rgb" in ents:
            out.truth = _images_at(recording, "truth/rgb", frames, [t for t, _ in out.predicted] or None)
    except Exception as exc:  # a recording whose contents are not laid out as harness/recording.py writes them
        out.notes.append(f"could not read all of {path.name} ({type(exc).__name__}: {exc})")
    return out
