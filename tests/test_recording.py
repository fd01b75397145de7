"""Episode recordings (harness/recording.py): written with rerun-sdk, read back through rerun's dataframe API,
found in a run folder by unit id or prefix, and "viewed" without spawning a viewer."""

import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from harness.core.api import EE_CONTROL, ActionChunk, Observation, Rollout4D
from harness.core.errors import HarnessError
from harness.core.geometry import CameraSpec
from harness.recording import (MAX_POINTS, EpisodeRecording, RecordingError, find_recording, read_recording,
                               recording_path, view, view_command, write_recording)

T, H, W = 5, 16, 16


def _episode(unit_id: str = "a1b2c3", xyz: bool = True, **over) -> EpisodeRecording:
    rng = np.random.default_rng(0)
    pred_xyz = rng.normal(size=(T, H, W, 3)).astype(np.float32)
    pred_xyz[0, :2] = np.nan  # no depth there: must be skipped, not drawn at the origin
    fields = dict(
        label="pointaction", task="maniskill/PickCube", seed=7, success=True,
        first_rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        predicted_rgb=rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8),
        predicted_xyz=pred_xyz if xyz else None,
        robot_mask=rng.random((T, H, W)) > 0.7,
        chunk=rng.normal(size=(T, 7)).astype(np.float32),
        predicted_ee=rng.normal(size=(T, 3)),
        executed_ee=rng.normal(size=(3 * T, 3)),
        camera=CameraSpec(np.array([[20.0, 0, 8], [0, 20.0, 8], [0, 0, 1]]), np.eye(4)),
    )
    fields.update(over)
    return EpisodeRecording(unit_id, **fields)


def _positions(path: Path, entity: str) -> list[int]:
    """Points per frame of `entity`, read straight from the file with rerun's dataframe API."""
    from rerun import dataframe as rdf

    rec = rdf.load_recording(path)
    table = rec.view(index="frame", contents=f"/{entity}").select().read_all()
    column = next(c for n, c in zip(table.column_names, table.columns) if n.endswith("Position3D"))
    return [len(cell) for cell in column.to_pylist()]


def test_a_written_recording_reads_back_with_its_entities_and_frames(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # rerun reports a bad batch as a warning and drops it: fail instead
        path = write_recording(recording_path(tmp_path, "a1b2c3"), _episode())
    assert path == tmp_path / "artifacts" / "recordings" / "a1b2c3.rrd" and path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["a1b2c3.rrd"]  # the temporary file was renamed
    info = read_recording(path)
    assert info["recording_id"] == "a1b2c3" and info["application_id"] == "pointaction-bench"
    assert info["frames"] == T
    ents = info["entities"]
    for per_frame in ("predicted/rgb", "predicted/points", "predicted/robot_mask", "chunk/ee_target"):
        assert ents[per_frame] == T, per_frame
    for static in ("first_frame", "chunk/ee_path", "predicted/ee_path", "executed/ee_path", "camera"):
        assert static in info["static"] and ents[static] == 0, static
    assert not any(e.startswith("truth/") for e in ents)
    assert info["meta"] == {"unit_id": "a1b2c3", "label": "pointaction", "task": "maniskill/PickCube",
                            "seed": 7, "success": True}
    counts = _positions(path, "predicted/points")
    assert counts == [H * W - 2 * W] + [H * W] * (T - 1)  # frame 0's two NaN rows are left out


def test_truth_frames_get_their_own_entities(tmp_path):
    rng = np.random.default_rng(1)
    rec = _episode(truth_rgb=rng.integers(0, 256, (T + 2, H, W, 3), dtype=np.uint8),
                   truth_xyz=rng.normal(size=(T + 2, H, W, 3)), success=None)
    info = read_recording(write_recording(tmp_path / "t.rrd", rec))
    assert info["entities"]["truth/rgb"] == T + 2 and info["entities"]["truth/points"] == T + 2
    assert info["frames"] == T + 2 and "success" not in info["meta"]


def test_an_rgb_only_recording_has_no_points(tmp_path):
    info = read_recording(write_recording(tmp_path / "rgb.rrd", _episode(xyz=False)))
    assert "predicted/points" not in info["entities"]
    assert info["entities"]["predicted/rgb"] == T and info["frames"] == T


def test_a_large_pointmap_is_subsampled_deterministically(tmp_path):
    rng = np.random.default_rng(2)
    big = dict(predicted_rgb=rng.integers(0, 256, (2, 72, 72, 3), dtype=np.uint8),
               predicted_xyz=rng.normal(size=(2, 72, 72, 3)), robot_mask=None, chunk=None, predicted_ee=None,
               first_rgb=None, camera=None)
    a = write_recording(tmp_path / "a.rrd", _episode("big", **big))
    b = write_recording(tmp_path / "b.rrd", _episode("big", **big))
    assert _positions(a, "predicted/points") == [MAX_POINTS, MAX_POINTS]
    from rerun import dataframe as rdf

    def points(p):
        t = rdf.load_recording(p).view(index="frame", contents="/predicted/points").select().read_all()
        return [t.column(n).to_pylist() for n in t.column_names if n.endswith("Position3D")]

    assert points(a) == points(b)


def test_from_episode_takes_the_harness_types():
    rng = np.random.default_rng(3)
    obs = Observation(proprio=np.zeros(3, np.float32), instruction="pick", rgb=np.zeros((H, W, 3), np.uint8))
    roll = Rollout4D(rgb=np.zeros((T, H, W, 3), np.uint8), xyz=rng.normal(size=(T, H, W, 3)).astype(np.float32))
    rec = EpisodeRecording.from_episode("u1", first_obs=obs, rollout=roll,
                                        chunk=ActionChunk(rng.normal(size=(T, 7)), EE_CONTROL, 0.1))
    assert rec.chunk.shape == (T, 7) and rec.predicted_xyz.dtype == np.float32 and rec.frames == T
    joint = EpisodeRecording.from_episode("u2", chunk=ActionChunk(np.zeros((T, 8)), "pd_joint_pos", 0.1))
    assert joint.chunk is None  # a joint-space chunk has no end-effector path to draw


@pytest.mark.parametrize("field, value", [
    ("first_rgb", np.zeros((H, W), np.uint8)),
    ("predicted_rgb", np.zeros((T, H, W, 3), np.float32)),
    ("predicted_xyz", np.zeros((T, H, W + 1, 3), np.float32)),
    ("robot_mask", np.zeros((T, H, W, 1), bool)),
    ("chunk", np.zeros((T, 2), np.float32)),
    ("executed_ee", np.zeros((4, 7), np.float32)),
    ("truth_rgb", np.zeros((H, W, 3), np.uint8)),
    ("seed", "7"),
])
def test_bad_shapes_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"EpisodeRecording\.{field}\b"):
        _episode(**{field: value})


def test_a_bad_unit_id_is_refused():
    with pytest.raises(ValueError, match="unit_id"):
        EpisodeRecording("../escape")


def test_an_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    import harness.recording as recording

    def boom(*_a):
        raise KeyboardInterrupt

    monkeypatch.setattr(recording, "_log_frames", boom)
    with pytest.raises(KeyboardInterrupt):
        write_recording(tmp_path / "x.rrd", _episode())
    assert list(tmp_path.iterdir()) == []


def test_disabled_rerun_is_reported_not_written_empty(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(RecordingError, match="RERUN"):
        write_recording(tmp_path / "x.rrd", _episode())
    assert list(tmp_path.iterdir()) == []


def test_a_file_that_is_not_a_recording_is_named(tmp_path):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    with pytest.raises(HarnessError, match="bad.rrd: not a rerun recording"):
        read_recording(bad)
    with pytest.raises(HarnessError, match="no such recording"):
        read_recording(tmp_path / "missing.rrd")


def _run_with(tmp_path, *unit_ids):
    for uid in unit_ids:
        write_recording(recording_path(tmp_path, uid), _episode(uid, xyz=False))
    return tmp_path


def test_find_recording_by_id_prefix_or_first(tmp_path):
    run = _run_with(tmp_path, "ab12", "ab34", "cd56")
    rec_dir = run / "artifacts" / "recordings"
    (rec_dir / ".ab99.rrd.x.tmp").write_bytes(b"")  # an unfinished write is not a recording
    assert find_recording(run, "cd") == rec_dir / "cd56.rrd"
    assert find_recording(run, "ab34") == rec_dir / "ab34.rrd"
    assert find_recording(run, None) == rec_dir / "ab12.rrd"
    with pytest.raises(HarnessError, match=r"ambiguous.*ab12, ab34"):
        find_recording(run, "ab")
    with pytest.raises(HarnessError, match="no recording of episode 'zz'"):
        find_recording(run, "zz")


def test_find_recording_without_recordings_says_to_record(tmp_path):
    with pytest.raises(HarnessError, match="--record"):
        find_recording(tmp_path, None)
    with pytest.raises(HarnessError, match="no such run folder"):
        find_recording(tmp_path / "nope", None)


def test_view_command_prints_the_path_and_returns_0(tmp_path, capsys, monkeypatch):
    def no_viewer(*_a, **_k):
        raise AssertionError("a test must not spawn a viewer")

    monkeypatch.setattr(subprocess, "Popen", no_viewer)
    run = _run_with(tmp_path, "ab12")
    path = (run / "artifacts" / "recordings" / "ab12.rrd").resolve()
    assert view_command(run, "ab", spawn=False) == 0
    out = capsys.readouterr().out
    assert "episode ab12: pointaction on maniskill/PickCube, seed 7, success, 5 frames" in out
    assert str(path) in out and f"rerun {path}" in out
    # spawn=True with no display falls back to the same hint, still without error
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert view(path, spawn=True) == 0
    assert f"rerun {path}" in capsys.readouterr().out
