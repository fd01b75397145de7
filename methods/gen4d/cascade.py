"""`cascade-depth`: our generated RGB, then a post-hoc monocular depth estimator on each frame, lifted
to world points through the camera: the role of the StreamVGGT, Depth-Anything-3 and MegaSAM cascades
(stand-in: the estimator is a small depth network trained here on the training set's RGB-D,
methods/pointaction/depth_net.py, in Depth-Anything-3's role). The RGB is PointAction's own, so the
two differ only in where the geometry comes from."""

from __future__ import annotations

import numpy as np

from harness.core.api import Observation, Rollout4D, WorldModel
from harness.core.geometry import depth_to_xyz
from methods.gen4d.base import World4DBase


class _Cascade(WorldModel):
    def __init__(self, method: "CascadeDepthMethod") -> None:
        self.method = method

    def generate(self, obs: Observation, instruction: str, horizon: int, seed: int) -> Rollout4D:
        if obs.camera is None:
            raise ValueError("cascade-depth lifts estimated depth through the camera: the observation has none")
        out = self.method.generate(obs, instruction, seed)
        rgb = out["rgb"][:horizon]
        depth = self.method.parts["depth"].predict(rgb)
        xyz = np.stack([depth_to_xyz(d, obs.camera) for d in depth]).astype(np.float32)
        return Rollout4D(rgb=rgb, xyz=xyz)


class CascadeDepthMethod(World4DBase):
    name = "cascade-depth"
    stand_in_for = "StreamVGGT / Depth-Anything-3 / MegaSAM on generated RGB"
    variant_name = "xyz-robot-da3"  # PointAction's world model and the depth network (the ablation's DA3 row)

    def world_model(self) -> WorldModel:
        if "world" not in self.parts or "depth" not in self.parts:
            raise RuntimeError("cascade-depth has no trained parts: load(checkpoint) first")
        return _Cascade(self)
