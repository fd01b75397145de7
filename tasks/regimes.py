"""Regimes: `id` (the training distribution), `ood-env` (novel table, floor and wall colours and
lighting, drawn deterministically per seed from a pool that training never uses), `ood-task` (the
unseen tasks). The regime is part of every unit id."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

# Training (id) keeps each simulator's own textures and lights; ood-env draws only from these,
# so its appearances are disjoint from training by construction.
OOD_COLOURS = {
    "teal": (0.0, 0.5, 0.5), "magenta": (0.75, 0.1, 0.6), "olive": (0.45, 0.45, 0.05),
    "navy": (0.08, 0.12, 0.45), "orange": (0.95, 0.5, 0.1), "lime": (0.5, 0.85, 0.2),
    "slate": (0.3, 0.35, 0.4), "crimson": (0.6, 0.05, 0.15), "sand": (0.85, 0.75, 0.5),
    "violet": (0.45, 0.25, 0.75), "charcoal": (0.15, 0.15, 0.15), "sky": (0.45, 0.7, 0.95),
}
OOD_LIGHT_SCALES = (0.45, 0.6, 1.5, 1.8)  # training lighting is 1.0


@dataclass(frozen=True)
class Appearance:
    table: str
    floor: str
    walls: str
    light_scale: float

    def rgb(self, part: str) -> np.ndarray:
        return np.array(OOD_COLOURS[getattr(self, part)], dtype=np.float32)


def ood_appearance(seed: int) -> Appearance:
    """The ood-env appearance of an episode: a function of its seed alone."""
    h = hashlib.sha256(f"ood-env:{seed}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(h[:8], "little"))
    names = list(OOD_COLOURS)
    table, floor, walls = rng.choice(len(names), size=3, replace=False)
    return Appearance(names[table], names[floor], names[walls],
                      float(OOD_LIGHT_SCALES[rng.integers(len(OOD_LIGHT_SCALES))]))
