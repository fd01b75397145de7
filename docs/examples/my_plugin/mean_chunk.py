"""`mean-chunk`: the average of the demos' first ee_pose chunks, played open loop, then held.

A worked example of a method of your own (README, "Adding your own method"): everything it uses comes
from harness.core.api, the contract every method is written against.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.core.api import (EE_CONTROL, POLICY, STEPS_PER_CHUNK_STEP, ActionChunk, Episode, Method, Observation,
                              Policy, TaskSpec, TrainRequest)


@dataclass(frozen=True)
class MeanChunkConfig:
    hold: int = 10  # rows of the last pose per call once the chunk has been played


class MeanChunkPolicy(Policy):
    """Per-episode state: whether the chunk has been played (never stored on the method)."""

    def __init__(self, chunk: np.ndarray, dt: float, hold: int) -> None:
        self.chunk, self.dt, self.hold, self.played = chunk, dt, hold, False

    def act(self, obs: Observation) -> ActionChunk:
        rows = np.repeat(self.chunk[-1:], self.hold, 0) if self.played else self.chunk
        self.played = True
        return ActionChunk(rows, EE_CONTROL, self.dt)


class MeanChunk(Method):
    name = "mean-chunk"
    Config = MeanChunkConfig
    capabilities = frozenset({POLICY})
    needs_training = True  # the harness records demos of the suite's training seeds and calls fit

    def fit(self, request: TrainRequest) -> dict:
        chunks = np.stack([c["ee_pose"] for c in request.demos.chunks()])  # (N, 49, 7)
        self.chunk = chunks.mean(0).astype(np.float32)
        self.chunk[:, 6] = np.sign(self.chunk[:, 6] + 1e-6)  # the gripper is open or closed, never between
        self.save(request.out)
        return {"demos": len(chunks)}

    def save(self, directory: Path) -> None:
        Path(directory).mkdir(parents=True, exist_ok=True)
        (Path(directory) / "mean_chunk.json").write_text(json.dumps(self.chunk.tolist()))

    def load(self, directory: Path) -> None:
        self.chunk = np.array(json.loads((Path(directory) / "mean_chunk.json").read_text()), np.float32)

    def policy(self, task: TaskSpec, episode: Episode) -> Policy:
        return MeanChunkPolicy(self.chunk, task.control_dt * STEPS_PER_CHUNK_STEP, self.config.hold)
