"""Expert demos in the LeRobot v3 layout: the documented schema, lossless geometry, 49-frame reads,
and pointmaps that line up with the scene."""

import json

import numpy as np
import pandas as pd
import pytest

from tasks.demos import DemoConfig, downsample_indices, read_episode, record_demos

V3_INFO_KEYS = {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
                "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path",
                "features"}
V3_FRAME_COLUMNS = {"observation.state", "action", "timestamp", "frame_index", "episode_index", "index",
                    "task_index", "action.ee_pose"}
V3_EPISODE_COLUMNS = {"episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                      "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                      "meta/episodes/file_index"}


@pytest.fixture(scope="module", params=["robosuite/Lift", "maniskill/PickCube"])
def dataset(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / request.param.replace("/", "_")
    from harness.catalog import TASKS

    result = record_demos(DemoConfig(task=request.param, n=3), TASKS.get(request.param), out, progress=lambda m: None)
    return request.param, out, result


def test_layout_follows_lerobot_v3(dataset):
    name, root, result = dataset
    info = json.loads((root / "meta" / "info.json").read_text())
    assert V3_INFO_KEYS <= set(info) and info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 3 == result["episodes"] and info["splits"] == {"train": "0:3"}
    data = pd.read_parquet(root / info["data_path"].format(chunk_index=0, file_index=0))
    assert V3_FRAME_COLUMNS <= set(data.columns) and len(data) == info["total_frames"]
    assert (data["index"].to_numpy() == np.arange(len(data))).all()
    eps = pd.read_parquet(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    assert V3_EPISODE_COLUMNS <= set(eps.columns)
    assert (eps["dataset_to_index"] - eps["dataset_from_index"] == eps["length"]).all()
    assert eps["length"].sum() == len(data)
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    assert list(tasks["task_index"]) == [0] and len(tasks.index[0]) > 5
    video_key = next(k for k, f in info["features"].items() if f["dtype"] == "video")
    video = root / info["video_path"].format(video_key=video_key, chunk_index=0, file_index=0)
    import cv2

    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(data)
    cap.release()
    for feat in ("observation.state", "action", "action.ee_pose"):
        width = info["features"][feat]["shape"][0]
        assert {len(x) for x in data[feat]} == {width}
    stats = json.loads((root / "meta" / "stats.json").read_text())  # LeRobot's: every feature, quantiles too
    assert set(stats) == set(info["features"])
    assert all(set(s) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
               for s in stats.values())


def test_read_downsamples_to_49_frames_and_rebuilds_xyz(dataset):
    name, root, _ = dataset
    ep = read_episode(root, 0)
    assert ep["rgb"].shape[0] == ep["xyz"].shape[0] == ep["state"].shape[0] == 49
    assert ep["indices"][0] == 0 and ep["depth"].dtype == np.float32 and ep["robot_mask"].dtype == bool
    full = read_episode(root, 0, frames=None)
    assert full["rgb"].shape[0] >= 40
    assert np.array_equal(downsample_indices(100, 49)[[0, -1]], [0, 99])


def test_a_process_reads_a_demo_folder_once_read_only_until_it_changes(dataset, tmp_path):
    """A suite's units share one read of a task's demos per process (shared_demo_chunks): the same
    clips as demo_chunks, arrays no trainer can write, and read again once a file in it changes."""
    import shutil

    from tasks import chunks

    _, root, _ = dataset
    copy = tmp_path / "demos"
    shutil.copytree(root, copy)
    first = chunks.shared_demo_chunks(copy)
    fresh = list(chunks.demo_chunks(copy))
    assert len(first) == len(fresh) == 3
    for a, b in zip(first, fresh):
        assert a.keys() == b.keys()
        for k, v in a.items():
            assert np.array_equal(v, b[k]) if isinstance(v, np.ndarray) else v == b[k]
    assert chunks.shared_demo_chunks(copy) is first
    with pytest.raises(ValueError, match="read-only"):
        first[0]["xyz"][0, 0, 0] = 0.0
    stats = copy / "meta" / "stats.json"
    stats.write_text(stats.read_text() + " ")
    assert chunks.shared_demo_chunks(copy) is not first
    held = chunks.READ_CACHE_BYTES
    try:  # past the byte cap, what was read is handed back but not held
        chunks.READ_CACHE_BYTES = 1
        once = chunks.shared_demo_chunks(copy, frames=9)
        assert chunks.shared_demo_chunks(copy, frames=9) is not once
    finally:
        chunks.READ_CACHE_BYTES = held


def test_recorded_pointmaps_put_table_pixels_on_the_table_plane(dataset):
    """Shown as a point cloud, a recorded episode lines up with the scene: the pixels that the
    simulator labels as table (not robot, at table height, in the table's extent) lie on its plane."""
    name, root, _ = dataset
    ep = read_episode(root, 0, frames=None)
    table_z = 0.0 if name.startswith("maniskill") else 0.8
    for t in (0, len(ep["xyz"]) // 2, len(ep["xyz"]) - 1):
        xyz = ep["xyz"][t].reshape(-1, 3)
        ok = np.isfinite(xyz).all(1) & ~ep["robot_mask"][t].reshape(-1)
        near = ok & (np.abs(xyz[:, 2] - table_z) < 0.05) & (np.abs(xyz[:, 0]) < 0.3) & (np.abs(xyz[:, 1]) < 0.3)
        pts = xyz[near]
        assert len(pts) > 200
        assert np.percentile(np.abs(pts[:, 2] - table_z), 90) < 0.01


def test_refuses_to_overwrite(dataset):
    from harness.core.errors import HarnessError

    name, root, _ = dataset
    with pytest.raises(HarnessError, match="already holds a dataset"):
        from harness.catalog import TASKS

        record_demos(DemoConfig(task=name, n=1), TASKS.get(name), root)


def test_robomimic_reader_reads_the_documented_layout(dataset, tmp_path):
    """A robomimic-layout HDF5 written from a recorded episode reads back through the importer."""
    import h5py

    from tasks.importers import read_robomimic

    name, root, _ = dataset
    ep = read_episode(root, 0, frames=None)
    path = tmp_path / "demo.hdf5"
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": name, "env_kwargs": {}})
        g = data.create_group("demo_0")
        g.create_dataset("actions", data=ep["action"])
        obs = g.create_group("obs")
        obs.create_dataset("agentview_image", data=ep["rgb"])
        obs.create_dataset("agentview_depth", data=ep["depth"][..., None])
        obs.create_dataset("robot0_joint_pos", data=ep["state"][:, :7])
    eps = read_robomimic(path)
    assert len(eps) == 1 and eps[0]["rgb"].shape[0] == 49 and eps[0]["env_name"] == name
    assert np.array_equal(eps[0]["rgb"], ep["rgb"][downsample_indices(len(ep["rgb"]))])


def test_lerobot_reader_refuses_other_versions(tmp_path):
    from harness.core.errors import HarnessError
    from tasks.importers import LeRobotV3

    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v2.1"}))
    with pytest.raises(HarnessError, match="v2.1"):
        LeRobotV3(tmp_path)
