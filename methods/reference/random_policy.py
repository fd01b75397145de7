"""`random`: uniform actions over the task's action box -- the floor of every table."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from harness.core.api import POLICY, ActionChunk, Episode, Method, Observation, Policy, TaskSpec


@dataclass(frozen=True)
class RandomConfig:
    chunk: int = 1  # actions per chunk


def episode_rng(name: str, seed: int) -> np.random.Generator:
    """A generator that depends only on (method name, episode seed), never on run order."""
    digest = hashlib.sha256(f"{name}:{seed}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


class RandomPolicy(Policy):
    def __init__(self, spec: TaskSpec, seed: int, config: RandomConfig) -> None:
        self.spec, self.config = spec, config
        self.rng = episode_rng("random", seed)

    def act(self, obs: Observation) -> ActionChunk:
        s = self.spec
        a = self.rng.uniform(s.action_low, s.action_high, size=(self.config.chunk, s.action_dim))
        return ActionChunk(a.astype(np.float32), s.control, s.control_dt)


class RandomMethod(Method):
    name = "random"
    Config = RandomConfig
    capabilities = frozenset({POLICY})

    def policy(self, task: TaskSpec, episode: Episode) -> RandomPolicy:
        return RandomPolicy(task, episode.seed, self.config)
