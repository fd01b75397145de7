"""`persistence`: the "nothing moves" world model. Every frame is the given first frame (RGB and its
true pointmap), so a static scene already scores perfectly; a 4D model that cannot beat it has learned
nothing about motion. Not trained, not a stand-in: a floor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.core.api import WORLD_MODEL, Method, Observation, Rollout4D, WorldModel


@dataclass(frozen=True)
class PersistenceConfig:
    pass


class _Repeat(WorldModel):
    def generate(self, obs: Observation, instruction: str, horizon: int, seed: int) -> Rollout4D:
        if obs.rgb is None or obs.xyz is None:
            raise ValueError("persistence repeats the first frame: it needs an observation with rgb and xyz")
        return Rollout4D(rgb=np.repeat(obs.rgb[None], horizon, 0), xyz=np.repeat(obs.xyz[None], horizon, 0),
                         robot_mask=None if obs.robot_mask is None else np.repeat(obs.robot_mask[None], horizon, 0))


class PersistenceMethod(Method):
    name = "persistence"
    Config = PersistenceConfig
    capabilities = frozenset({WORLD_MODEL})
    needs_images = True

    def world_model(self) -> WorldModel:
        return _Repeat()
