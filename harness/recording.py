"""Rerun recordings of one episode: what the method predicted (RGB, a 4D pointmap, the robot mask, its action
chunk) beside what was executed, saved as `RUN/artifacts/recordings/<unit_id>.rrd` and opened by
`harness view RUN [EPISODE]` in the rerun viewer (rerun-sdk 0.23).

Entity layout of a recording (`frame` is a sequence timeline, one step per predicted frame / chunk row;
"static" entities have no time and show on every frame):

    meta                   static  TextDocument: a markdown card (unit, label, task, seed, success, frames)
                           frame 0 AnyValues unit_id, label, task, seed, success (seed / success only when
                                   known), for programs. At frame 0, not static: then every recording, even
                                   one without frames, has the `frame` timeline that read_recording's
                                   dataframe views are indexed by
    first_frame            static  Image: the episode's first observed RGB
    camera                 static  Transform3D (camera-to-world) + Pinhole (intrinsics, OpenCV axes), when a
                                   camera is given: the frustum the frames were seen from
    predicted/rgb          frame   Image per predicted frame
    predicted/points       frame   Points3D per frame: the predicted world-frame pointmap (metres), coloured by
                                   the predicted RGB; non-finite points dropped, then at most MAX_POINTS per
                                   frame kept by a fixed-seed draw, so a recording is small and reproducible
    predicted/robot_mask   frame   SegmentationImage per frame: class 1 = robot, 0 = background, in the
                                   viewer's own class colours; an image, not points, so it works for RGB-only
                                   models too and overlays predicted/rgb. (No AnnotationContext naming the
                                   class: rerun-sdk 0.23.1 cannot build one under numpy 1.x, ClassId.__array__
                                   passes `copy=` to np.asarray.)
    chunk/ee_path          static  LineStrips3D: the action chunk's end-effector xyz, row by row
    chunk/ee_target        frame   Points3D: the chunk row of this frame (where the arm is told to be)
    predicted/ee_path      static  LineStrips3D: the end-effector path read off the prediction
    executed/ee_path       static  LineStrips3D: the end-effector path actually executed
    truth/rgb              frame   Image per recorded ground-truth frame (4D-generation episodes)
    truth/points           frame   Points3D per ground-truth frame, drawn like predicted/points

An entity whose data is absent (an RGB-only model has no xyz) is not written at all. The world is logged
right-handed, z up (both simulators' convention).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from harness.core.api import EE_CONTROL, ActionChunk, Observation, Rollout4D
from harness.core.errors import HarnessError
from harness.core.geometry import CameraSpec

__all__ = ["APPLICATION_ID", "FRAME_TIMELINE", "MAX_POINTS", "EpisodeRecording", "RecordingError",
           "write_recording", "read_recording", "recording_path", "recordings_dir", "find_recording",
           "viewer_command", "view", "view_command"]

APPLICATION_ID = "pointaction-bench"
FRAME_TIMELINE = "frame"
MAX_POINTS = 4096  # per frame: a 256x256 pointmap is 65k points, more than a viewer needs to show the shape
POINT_SEED = 0  # the subsample draw: fixed, so the same episode always writes the same points
META_FIELDS = ("unit_id", "label", "task", "seed", "success")
ROBOT_CLASS = 1  # the robot's class id in predicted/robot_mask (0 = background)


class RecordingError(HarnessError):
    """A recording that cannot be found, written or read; the message names the file and the fix."""


# --- the data ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeRecording:
    """What one episode's recording shows. Every field but `unit_id` is optional; arrays are checked (and
    cast to their dtype) when the recording is made, so a wrong shape fails here, naming the field."""

    unit_id: str
    label: str = ""
    task: str = ""
    seed: int | None = None
    first_rgb: np.ndarray | None = None  # (H, W, 3) uint8
    predicted_rgb: np.ndarray | None = None  # (T, H, W, 3) uint8
    predicted_xyz: np.ndarray | None = None  # (T, H, W, 3) float32, world frame, metres
    robot_mask: np.ndarray | None = None  # (T, H, W) bool, on the predicted frames
    chunk: np.ndarray | None = None  # (T, D) float32 ee_pose rows: x, y, z, rx, ry, rz, gripper
    predicted_ee: np.ndarray | None = None  # (T, 3) float32
    executed_ee: np.ndarray | None = None  # (K, 3) float32, the end-effector path actually executed
    truth_rgb: np.ndarray | None = None  # (T', H, W, 3) uint8, recorded ground truth
    truth_xyz: np.ndarray | None = None  # (T', H, W, 3) float32
    success: bool | None = None
    camera: CameraSpec | None = None  # the camera the frames were seen from (drawn as a frustum)

    def __post_init__(self) -> None:
        _check_scalars(self)
        for name, value in _checked_arrays(self).items():
            object.__setattr__(self, name, value)

    @property
    def frames(self) -> int:
        """Steps on the `frame` timeline: the longest of the predicted, chunk and truth sequences."""
        lengths = [len(a) for a in (self.predicted_rgb, self.predicted_xyz, self.robot_mask, self.chunk,
                                    self.truth_rgb, self.truth_xyz) if a is not None]
        return max(lengths, default=0)

    @classmethod
    def from_episode(cls, unit_id: str, *, label: str = "", task: str = "", seed: int | None = None,
                     first_obs: Observation | None = None, rollout: Rollout4D | None = None,
                     chunk: ActionChunk | None = None, predicted_ee: np.ndarray | None = None,
                     executed_ee: np.ndarray | None = None, truth: Mapping[str, Any] | None = None,
                     success: bool | None = None) -> EpisodeRecording:
        """Build a recording from the harness's own types: the first `Observation`, a `Rollout4D`, the
        first `ActionChunk` (only an EE_CONTROL chunk has an end-effector path to draw) and a truth dict
        with `rgb` / `xyz` (e.g. `PrivilegedAccess.expert_future`)."""
        rows = chunk.actions if chunk is not None and chunk.control == EE_CONTROL else None
        return cls(unit_id=unit_id, label=label, task=task, seed=seed, success=success,
                   first_rgb=first_obs.rgb if first_obs is not None else None,
                   camera=first_obs.camera if first_obs is not None else None,
                   predicted_rgb=rollout.rgb if rollout is not None else None,
                   predicted_xyz=rollout.xyz if rollout is not None else None,
                   robot_mask=rollout.robot_mask if rollout is not None else None,
                   chunk=rows, predicted_ee=predicted_ee, executed_ee=executed_ee,
                   truth_rgb=truth.get("rgb") if truth else None, truth_xyz=truth.get("xyz") if truth else None)


def _check_scalars(rec: EpisodeRecording) -> None:
    """The id names the file and the recording: a plain, non-empty name without path separators."""
    uid = rec.unit_id
    if not isinstance(uid, str) or not uid or "/" in uid or "\\" in uid or uid.startswith("."):
        raise ValueError(f"EpisodeRecording.unit_id must be a non-empty file name (the unit's id); got {uid!r}")
    for name in ("label", "task"):
        if not isinstance(getattr(rec, name), str):
            raise ValueError(f"EpisodeRecording.{name} must be a str; got {type(getattr(rec, name)).__name__}")
    if rec.seed is not None and (isinstance(rec.seed, bool) or not isinstance(rec.seed, (int, np.integer))):
        raise ValueError(f"EpisodeRecording.seed must be an int or None; got {rec.seed!r}")
    if rec.success is not None and not isinstance(rec.success, (bool, np.bool_)):
        raise ValueError(f"EpisodeRecording.success must be a bool or None; got {rec.success!r}")
    if rec.camera is not None and not isinstance(rec.camera, CameraSpec):
        raise ValueError(f"EpisodeRecording.camera must be a CameraSpec or None; got {type(rec.camera).__name__}")


def _rgb(name: str, value: Any, ndim: int) -> np.ndarray:
    """uint8 RGB with `ndim` dims ending in 3. No silent rescaling: floats in [0, 1] would be guessed wrong."""
    a = np.asarray(value)
    want = "(H, W, 3)" if ndim == 3 else "(T, H, W, 3)"
    if a.ndim != ndim or a.shape[-1] != 3:
        raise ValueError(f"EpisodeRecording.{name} must be {want} uint8; got shape {a.shape}")
    if a.dtype != np.uint8:
        raise ValueError(f"EpisodeRecording.{name} must be uint8 (0..255); got {a.dtype}: convert it first, "
                         f"e.g. (x * 255).clip(0, 255).astype(np.uint8)")
    return a


def _xyz(name: str, value: Any) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim != 4 or a.shape[-1] != 3 or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"EpisodeRecording.{name} must be (T, H, W, 3) float (world metres); got shape "
                         f"{a.shape} {a.dtype}")
    return a.astype(np.float32, copy=False)


def _rows(name: str, value: Any, what: str, exact: int | None, least: int = 3) -> np.ndarray:
    """A float (N, C) table: C == exact, or C >= least when exact is None."""
    a = np.asarray(value)
    cols_ok = a.ndim == 2 and (a.shape[1] == exact if exact is not None else a.shape[1] >= least)
    if not cols_ok or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"EpisodeRecording.{name} must be {what} float; got shape {a.shape} {a.dtype}")
    return a.astype(np.float32, copy=False)


def _same_frames(name: str, a: np.ndarray, ref_name: str, ref: np.ndarray | None) -> None:
    """Pixel-aligned sequences must share (T, H, W) with the RGB they are drawn against."""
    if ref is not None and a.shape[:3] != ref.shape[:3]:
        raise ValueError(f"EpisodeRecording.{name} has (T, H, W) = {a.shape[:3]} but {ref_name} has "
                         f"{ref.shape[:3]}: they must describe the same frames")


def _checked_arrays(rec: EpisodeRecording) -> dict[str, np.ndarray]:
    """Each present array, validated and cast; ValueError names the first bad field."""
    out: dict[str, np.ndarray] = {}
    if rec.first_rgb is not None:
        out["first_rgb"] = _rgb("first_rgb", rec.first_rgb, 3)
    if rec.predicted_rgb is not None:
        out["predicted_rgb"] = _rgb("predicted_rgb", rec.predicted_rgb, 4)
    if rec.predicted_xyz is not None:
        out["predicted_xyz"] = _xyz("predicted_xyz", rec.predicted_xyz)
        _same_frames("predicted_xyz", out["predicted_xyz"], "predicted_rgb", out.get("predicted_rgb"))
    if rec.robot_mask is not None:
        m = np.asarray(rec.robot_mask)
        if m.ndim != 3 or not (m.dtype == bool or np.issubdtype(m.dtype, np.integer)):
            raise ValueError(f"EpisodeRecording.robot_mask must be (T, H, W) bool; got shape {m.shape} {m.dtype}")
        out["robot_mask"] = m != 0
        ref_name = "predicted_rgb" if "predicted_rgb" in out else "predicted_xyz"
        _same_frames("robot_mask", out["robot_mask"], ref_name, out.get(ref_name))
    if rec.chunk is not None:
        out["chunk"] = _rows("chunk", rec.chunk, "(T, D >= 3) ee_pose rows (x, y, z, rx, ry, rz, gripper)", None)
    for name in ("predicted_ee", "executed_ee"):
        if getattr(rec, name) is not None:
            out[name] = _rows(name, getattr(rec, name), "(N, 3) xyz", 3)
    if rec.truth_rgb is not None:
        out["truth_rgb"] = _rgb("truth_rgb", rec.truth_rgb, 4)
    if rec.truth_xyz is not None:
        out["truth_xyz"] = _xyz("truth_xyz", rec.truth_xyz)
        _same_frames("truth_xyz", out["truth_xyz"], "truth_rgb", out.get("truth_rgb"))
    return out


# --- writing -----------------------------------------------------------------------------------------------


def _subsample(xyz: np.ndarray, rgb: np.ndarray | None, rng: np.random.Generator,
               limit: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray | None]:
    """One frame's finite points (and their colours), at most `limit` of them, in pixel order."""
    pts = xyz.reshape(-1, 3)
    keep = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if len(keep) > limit:
        keep = np.sort(rng.choice(keep, size=limit, replace=False))
    colors = rgb.reshape(-1, 3)[keep] if rgb is not None else None
    return pts[keep], colors


def _finite_rows(path: np.ndarray) -> np.ndarray:
    """A path's rows with finite xyz: a NaN vertex would break the whole strip in the viewer."""
    xyz = path[:, :3]
    return xyz[np.isfinite(xyz).all(axis=1)]


def _meta_markdown(rec: EpisodeRecording) -> str:
    success = "unknown" if rec.success is None else ("yes" if rec.success else "no")
    return "\n".join([f"# {rec.label or rec.unit_id}", "", f"- unit: `{rec.unit_id}`", f"- task: {rec.task or '-'}",
                      f"- seed: {rec.seed if rec.seed is not None else '-'}", f"- success: {success}",
                      f"- frames: {rec.frames}"])


def _log_static(stream: Any, rr: Any, rec: EpisodeRecording) -> None:
    """Everything without time: metadata, the first frame, the camera, the whole paths."""
    stream.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    stream.log("meta", rr.TextDocument(_meta_markdown(rec), media_type=rr.MediaType.MARKDOWN), static=True)
    values = {"unit_id": rec.unit_id, "label": rec.label, "task": rec.task}
    if rec.seed is not None:
        values["seed"] = int(rec.seed)
    if rec.success is not None:
        values["success"] = bool(rec.success)
    stream.set_time(FRAME_TIMELINE, sequence=0)  # see the module docstring: `meta` keeps the timeline alive
    stream.log("meta", rr.AnyValues(**values))
    if rec.first_rgb is not None:
        stream.log("first_frame", rr.Image(rec.first_rgb), static=True)
    if rec.camera is not None:
        _log_camera(stream, rr, rec.camera, rec)
    for entity, path in (("chunk/ee_path", rec.chunk), ("predicted/ee_path", rec.predicted_ee),
                         ("executed/ee_path", rec.executed_ee)):
        if path is not None:
            stream.log(entity, rr.LineStrips3D([_finite_rows(path)]), static=True)


def _log_camera(stream: Any, rr: Any, camera: CameraSpec, rec: EpisodeRecording) -> None:
    """The frustum needs an image size: take it from whichever frames are present."""
    frames = next((a for a in (rec.first_rgb, rec.predicted_rgb, rec.truth_rgb) if a is not None), None)
    c2w = np.asarray(camera.cam2world, dtype=np.float64)
    stream.log("camera", rr.Transform3D(translation=c2w[:3, 3], mat3x3=c2w[:3, :3]), static=True)
    if frames is not None:
        h, w = frames.shape[-3:-1]
        stream.log("camera", rr.Pinhole(image_from_camera=np.asarray(camera.intrinsics, dtype=np.float64),
                                        resolution=[w, h], camera_xyz=rr.ViewCoordinates.RDF), static=True)


def _log_frames(stream: Any, rr: Any, rec: EpisodeRecording) -> None:
    """One `frame` step per predicted frame / chunk row / truth frame, each entity where it has data."""
    rng = np.random.default_rng(POINT_SEED)
    for t in range(rec.frames):
        stream.set_time(FRAME_TIMELINE, sequence=t)
        _log_sequence(stream, rr, "predicted", rec.predicted_rgb, rec.predicted_xyz, t, rng)
        if rec.robot_mask is not None and t < len(rec.robot_mask):
            stream.log("predicted/robot_mask", rr.SegmentationImage(rec.robot_mask[t].astype(np.uint8) * ROBOT_CLASS))
        if rec.chunk is not None and t < len(rec.chunk) and np.isfinite(rec.chunk[t, :3]).all():
            stream.log("chunk/ee_target", rr.Points3D(rec.chunk[t:t + 1, :3], radii=0.01))
        _log_sequence(stream, rr, "truth", rec.truth_rgb, rec.truth_xyz, t, rng)


def _log_sequence(stream: Any, rr: Any, prefix: str, rgb: np.ndarray | None, xyz: np.ndarray | None, t: int,
                  rng: np.random.Generator) -> None:
    """`prefix`/rgb and `prefix`/points at frame t, if that sequence reaches t."""
    frame_rgb = rgb[t] if rgb is not None and t < len(rgb) else None
    if frame_rgb is not None:
        stream.log(f"{prefix}/rgb", rr.Image(frame_rgb))
    if xyz is not None and t < len(xyz):
        pts, colors = _subsample(xyz[t], frame_rgb, rng)
        stream.log(f"{prefix}/points", rr.Points3D(pts, colors=colors))


def _open_stream(rr: Any, unit_id: str, tmp: Path, path: Path) -> Any:
    """A stream saving to `tmp` (renamed to `path` later). RERUN=off in the environment disables every new
    stream, which would silently write nothing: say so instead."""
    stream = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=unit_id)
    if not rr.is_enabled(stream):
        raise RecordingError(f"cannot write {path}: rerun logging is disabled (the RERUN environment variable "
                             f"is {os.environ.get('RERUN')!r}); unset RERUN to record episodes")
    stream.save(tmp)
    return stream


def write_recording(path: Path, rec: EpisodeRecording) -> Path:
    """Write `rec` as a rerun `.rrd` at `path` (no viewer, no network) and return `path`.

    The data goes to a hidden temporary file in the same folder, renamed over `path` once complete, so an
    interrupted write never leaves a half recording where `find_recording` would pick it up."""
    import rerun as rr

    if not isinstance(rec, EpisodeRecording):
        raise ValueError(f"write_recording needs an EpisodeRecording; got {type(rec).__name__}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        stream = _open_stream(rr, rec.unit_id, tmp, path)
        try:
            _log_static(stream, rr, rec)
            _log_frames(stream, rr, rec)
            stream.flush(blocking=True)
        finally:
            stream.disconnect()  # closes the file sink: everything is on disk before the rename
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


# --- reading -----------------------------------------------------------------------------------------------


def _load(path: Path) -> Any:
    from rerun import dataframe as rdf

    if not path.is_file():
        raise RecordingError(f"{path}: no such recording file")
    try:
        return rdf.load_recording(path)
    except Exception as exc:  # the bindings raise ValueError / OSError / their own types: all mean "not an rrd"
        raise RecordingError(f"{path}: not a rerun recording ({type(exc).__name__}: {exc}); write it with "
                             f"write_recording (`--record`) or open it with the rerun version that made it") from exc


def _entity_columns(recording: Any) -> dict[str, bool]:
    """entity path (as logged, no leading '/') -> static?  Rerun's own `__properties` entities are left out."""
    entities: dict[str, bool] = {}
    for col in recording.schema().component_columns():
        if col.component_name.endswith("Indicator"):
            continue  # indicators only mark the archetype; they carry no data
        ent = col.entity_path.lstrip("/")
        if ent.startswith("__") or not ent:
            continue
        entities[ent] = entities.get(ent, True) and col.is_static
    return entities


def _frame_steps(recording: Any, entity: str) -> list[int]:
    """The `frame` steps at which `entity` (that entity alone, not its children) has data."""
    view = recording.view(index=FRAME_TIMELINE, contents=f"/{entity}")
    return view.select(FRAME_TIMELINE).read_all().column(FRAME_TIMELINE).to_pylist()


def _meta_values(recording: Any) -> dict[str, Any]:
    """The AnyValues of `meta` at frame 0 (unit_id, label, task, seed, success), as plain Python values."""
    table = recording.view(index=FRAME_TIMELINE, contents="/meta").select().read_all()
    out: dict[str, Any] = {}
    if not table.num_rows:
        return out
    for name, column in zip(table.column_names, table.columns):
        key = name.split(":", 1)[-1]
        cell = column.to_pylist()[0]
        if key in META_FIELDS and cell is not None:
            out[key] = cell[0] if isinstance(cell, list) and cell else cell
    return out


def read_recording(path: Path) -> dict:
    """Load a `.rrd` through rerun-sdk and summarise it: `recording_id`, `application_id`, `entities`
    (entity path -> rows on the `frame` timeline; 0 for a static entity, 1 for `meta`), `static` (the
    static-only entity paths), `frames` (distinct `frame` steps holding data other than `meta`) and `meta`
    (unit_id, label, task, seed, success as logged)."""
    path = Path(path)
    recording = _load(path)
    entities = _entity_columns(recording)
    has_frames = FRAME_TIMELINE in {c.name for c in recording.schema().index_columns()}
    steps = {ent: ([] if static or not has_frames else _frame_steps(recording, ent))
             for ent, static in sorted(entities.items())}
    frames = set().union(*(set(v) for ent, v in steps.items() if ent != "meta"))
    return {"recording_id": recording.recording_id(), "application_id": recording.application_id(),
            "entities": {ent: len(v) for ent, v in steps.items()},
            "static": sorted(e for e, s in entities.items() if s), "frames": len(frames),
            "meta": _meta_values(recording) if has_frames and "meta" in entities else {}}


# --- finding and viewing -----------------------------------------------------------------------------------


def recordings_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "artifacts" / "recordings"


def recording_path(run_dir: Path, unit_id: str) -> Path:
    """Where a run keeps the recording of unit `unit_id`."""
    return recordings_dir(run_dir) / f"{unit_id}.rrd"


def find_recording(run_dir: Path, episode: str | None = None) -> Path:
    """The recording of `episode` (a unit id or a unique prefix of one) in a run folder; with no episode,
    the only one, or the first by unit id."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordingError(f"{run_dir}: no such run folder")
    found = sorted(recordings_dir(run_dir).glob("*.rrd")) if recordings_dir(run_dir).is_dir() else []
    if not found:
        raise RecordingError(f"{run_dir}: no episode recordings in {recordings_dir(run_dir)}; rerun the suite "
                             f"with `--record` to save one per episode")
    if episode is None:
        return found[0]
    exact = [p for p in found if p.stem == episode]
    if exact:
        return exact[0]
    matches = [p for p in found if p.stem.startswith(episode)]
    if len(matches) == 1:
        return matches[0]
    if not matches:
        sample = ", ".join(p.stem for p in found[:10]) + (" ..." if len(found) > 10 else "")
        raise RecordingError(f"{run_dir}: no recording of episode {episode!r}; recorded: {sample}")
    raise RecordingError(f"{run_dir}: episode {episode!r} is ambiguous, it prefixes {len(matches)} recordings: "
                         f"{', '.join(p.stem for p in matches)}; give more of the unit id")


def viewer_command() -> list[str] | None:
    """How to start the rerun viewer: the `rerun` executable beside this Python (the venv's), on PATH, or
    `python -m rerun_cli`; None when rerun-sdk's viewer is not installed."""
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if beside.is_file():
        return [str(beside)]
    on_path = shutil.which("rerun")
    if on_path:
        return [on_path]
    if importlib.util.find_spec("rerun_cli") is not None:
        return [sys.executable, "-m", "rerun_cli"]
    return None


def _has_display() -> bool:
    """Linux/BSD need an X or Wayland display for the native viewer; macOS and Windows always have one."""
    if sys.platform.startswith(("darwin", "win")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _print_fallback(path: Path, why: str) -> None:
    """The path and the command to open it on a machine with a display (rerun-sdk installed there too)."""
    print(f"recording: {path}")
    print(f"{why}; to open it (here or wherever the file is copied, with rerun-sdk installed):\n  rerun {path}")


def view(path: Path, spawn: bool = True) -> int:
    """Open `path` in the rerun viewer, detached, and return 0. Without a viewer or a display (or with
    spawn=False) print the path and the command to open it elsewhere, and still return 0."""
    path = Path(path).resolve()
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording file")
    cmd = viewer_command()
    if not spawn:
        _print_fallback(path, "not starting a viewer")
        return 0
    if cmd is None:
        _print_fallback(path, "the rerun viewer is not installed (pip install rerun-sdk)")
        return 0
    if not _has_display():
        _print_fallback(path, "no display (DISPLAY / WAYLAND_DISPLAY unset)")
        return 0
    try:
        proc = subprocess.Popen([*cmd, str(path)], stdin=subprocess.DEVNULL, start_new_session=True)
    except OSError as exc:
        _print_fallback(path, f"could not start the viewer ({exc})")
        return 0
    time.sleep(0.5)  # a viewer that cannot open a window exits at once: report it instead of going quiet
    if proc.poll() not in (None, 0):
        _print_fallback(path, f"the viewer exited with status {proc.returncode}")
        return 0
    print(f"opened {path} in the rerun viewer (pid {proc.pid})")
    return 0


def view_command(run_dir: Path, episode: str | None = None, spawn: bool = True) -> int:
    """`harness view RUN [EPISODE]`: find the episode's recording, summarise it, open it."""
    path = find_recording(run_dir, episode)
    info = read_recording(path)
    meta = info["meta"]
    success = {True: "success", False: "failure"}.get(meta.get("success"), "outcome unknown")
    print(f"episode {info['recording_id']}: {meta.get('label') or '-'} on {meta.get('task') or '-'}, "
          f"seed {meta.get('seed', '-')}, {success}, {info['frames']} frames")
    return view(path, spawn=spawn)
