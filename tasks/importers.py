"""Readers for the data the paper used, for users who have it: LeRobot v3 datasets (DROID and
BridgeData V2 are published in that layout) and robomimic HDF5 (RoboCasa's demos). Both give the
same episode dict: rgb (T,H,W,3) uint8, state, action, instruction, and depth / cameras where the
source has them; `frames=49` downsamples uniformly, as the paper does."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from harness.core.api import PAPER_FRAMES
from harness.core.errors import HarnessError


def downsample_indices(length: int, frames: int = PAPER_FRAMES) -> np.ndarray:
    """`frames` indices spread uniformly over an episode, first and last included."""
    return np.round(np.linspace(0, length - 1, frames)).astype(int)


class LeRobotV3:
    """A LeRobot v3 dataset folder, read through its own meta/info.json path templates."""

    def __init__(self, root: Path) -> None:
        import pandas as pd

        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.is_file():
            raise HarnessError(f"{self.root}: no meta/info.json; is this a LeRobot dataset folder?")
        self.info = json.loads(info_path.read_text())
        version = str(self.info.get("codebase_version", ""))
        if not version.startswith("v3"):
            raise HarnessError(f"{info_path}: codebase_version {version!r}; this reader takes LeRobot v3 "
                               "(convert v2 datasets with LeRobot's own v2-to-v3 script)")
        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise HarnessError(f"{self.root}: no meta/episodes/chunk-*/file-*.parquet")
        self.episodes = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
        self.fps = float(self.info["fps"])
        self.video_keys = [k for k, f in self.info["features"].items() if f.get("dtype") == "video"]

    def __len__(self) -> int:
        return len(self.episodes)

    def _row(self, episode: int):
        row = self.episodes[self.episodes["episode_index"] == episode]
        if row.empty:
            raise HarnessError(f"{self.root}: no episode {episode} (it has {len(self)})")
        return row.iloc[0]

    def episode(self, episode: int, frames: int | None = PAPER_FRAMES, video_key: str | None = None) -> dict:
        import cv2
        import pandas as pd

        row = self._row(episode)
        data_file = self.root / self.info["data_path"].format(
            chunk_index=int(row["data/chunk_index"]), file_index=int(row["data/file_index"]))
        data = pd.read_parquet(data_file)
        d = data[data["episode_index"] == episode].sort_values("frame_index")
        length = int(row["length"])
        out = {"state": np.array(d["observation.state"].tolist(), np.float32),
               "action": np.array(d["action"].tolist(), np.float32),
               "instruction": list(row["tasks"])[0] if "tasks" in row else ""}
        key = video_key or (self.video_keys[0] if self.video_keys else None)
        if key:
            path = self.root / self.info["video_path"].format(
                video_key=key, chunk_index=int(row[f"videos/{key}/chunk_index"]),
                file_index=int(row[f"videos/{key}/file_index"]))
            cap = cv2.VideoCapture(str(path))
            cap.set(cv2.CAP_PROP_POS_FRAMES, int(round(float(row[f"videos/{key}/from_timestamp"]) * self.fps)))
            rgb = []
            for _ in range(length):
                ok, frame = cap.read()
                if not ok:
                    raise HarnessError(f"{path}: ends before episode {episode}'s {length} frames do")
                rgb.append(frame[..., ::-1])
            cap.release()
            out["rgb"] = np.stack(rgb)
        sel = np.arange(length) if frames is None else downsample_indices(length, frames)
        out = {k: (v[sel] if isinstance(v, np.ndarray) else v) for k, v in out.items()}
        out["indices"] = sel
        return out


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
