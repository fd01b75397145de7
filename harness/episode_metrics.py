"""Per-episode metrics a suite may ask for (`metrics:` in its YAML), computed by the harness beside
success and logged in the record's `metrics`: measured quantities that move when a method breaks
even where success cannot (a trained method at CI size that rarely succeeds).

    action_error       metres: mean distance, over the rows of the policy's first ee_pose chunk,
                       between each row's end-effector target and the scripted expert's from the
                       same seed (its chunk in the same time base: row j is control step
                       j * STEPS_PER_CHUNK_STEP; the expert's last row repeats once it is done)
    action_error_hold  the same distance for a policy that holds its starting pose: the floor a
                       method that does nothing scores
    action_error_blind the same distance for a policy blind to its observation: the mean of the
                       expert's chunks over the method's training seeds (what a decoder that ignores
                       its input learns). `harness check` detects a collapse only when the reference
                       is better than both floors by more than the tolerance

    path_error         metres: the symmetric mean nearest-point distance between the chunk's ee positions
                       and the reference chunk's (the route, whatever the timing), with the same two
                       floors (path_error_hold, path_error_blind); the replay regime's second number
                       (harness/replay.py)

All are absent for a policy whose first chunk is in the task's native control.
"""

from __future__ import annotations

import numpy as np

from harness.core.api import EE_CONTROL

EPISODE_METRICS = {"action_error": ("action_error", "action_error_hold", "action_error_blind")}  # name -> keys
# Logged by replay units (harness/replay.py) whatever the suite's `metrics:` say.
REPLAY_METRICS = ("action_error", "path_error")
BLIND_SEEDS = 20  # the blind floor's seeds for a method trained on no demos: the suite's first training seeds


def _held(rows: np.ndarray, n: int) -> np.ndarray:
    """The first `n` ee positions of an ee_pose chunk; past its end the expert holds its last target."""
    rows = np.asarray(rows, np.float64)[:, :3]
    return rows[np.minimum(np.arange(n), len(rows) - 1)]


def blind_rows(expert_chunks: list[np.ndarray]) -> np.ndarray:
    """The mean ee positions over expert chunks (each held at its last target up to the longest)."""
    n = max(len(c) for c in expert_chunks)
    return np.mean([_held(c, n) for c in expert_chunks], axis=0)


def _error(rows: np.ndarray, ref: np.ndarray) -> float:
    return round(float(np.linalg.norm(rows - ref, axis=1).mean()), 6)


def action_error(first_chunk, start_position: np.ndarray, expert_rows: np.ndarray, blind: np.ndarray) -> dict:
    """`first_chunk`: the policy's first ActionChunk; `expert_rows`: (T', 7) the expert's ee_pose chunk
    from the episode's seed; `blind`: (T'', 3) `blind_rows` over the training seeds' expert chunks."""
    if first_chunk is None or first_chunk.control != EE_CONTROL:
        return {}
    rows = np.asarray(first_chunk.actions, np.float64)[:, :3]
    ref = _held(expert_rows, len(rows))
    hold = np.repeat(np.asarray(start_position, np.float64)[None], len(rows), 0)
    return {"action_error": _error(rows, ref), "action_error_hold": _error(hold, ref),
            "action_error_blind": _error(_held(blind, len(rows)), ref)}


def _path_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-point distance between two point sequences (N, 3) and (M, 3)."""
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    return round(float((d.min(1).mean() + d.min(0).mean()) / 2), 6)


def path_error(first_chunk, start_position: np.ndarray, reference_rows: np.ndarray, blind: np.ndarray) -> dict:
    """As `action_error`, for the route: the chunk's ee positions against the reference chunk's (each as
    long as the policy's chunk, the reference held at its last target), ignoring timing."""
    if first_chunk is None or first_chunk.control != EE_CONTROL:
        return {}
    rows = np.asarray(first_chunk.actions, np.float64)[:, :3]
    ref = _held(reference_rows, len(rows))
    hold = np.asarray(start_position, np.float64)[None]
    return {"path_error": _path_distance(rows, ref), "path_error_hold": _path_distance(hold, ref),
            "path_error_blind": _path_distance(_held(blind, len(rows)), ref)}
