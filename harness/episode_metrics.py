"""Per-episode metrics a suite may ask for (`metrics:` in its YAML), computed by the harness beside
success and logged in the record's `metrics`: measured quantities that move when a method breaks
even where success cannot (a trained method at CI size that rarely succeeds).

    action_error       metres: mean distance, over the rows of the policy's first ee_pose chunk,
                       between each row's end-effector target and the scripted expert's from the
                       same seed (its chunk in the same time base: row j is control step
                       j * STEPS_PER_CHUNK_STEP; the expert's last row repeats once it is done)
    action_error_hold  the same distance for a policy that holds its starting pose: the floor a
                       method that does nothing scores (`harness check` uses it to tell whether a
                       collapse would be detected)

Both are None (absent) for a policy whose first chunk is in the task's native control.
"""

from __future__ import annotations

import numpy as np

from harness.core.api import EE_CONTROL

EPISODE_METRICS = {"action_error": ("action_error", "action_error_hold")}  # suite name -> logged keys


def action_error(first_chunk, start_position: np.ndarray, expert_rows: np.ndarray) -> dict:
    """`first_chunk`: the policy's first ActionChunk; `expert_rows`: (T', 7) the expert's ee_pose chunk."""
    if first_chunk is None or first_chunk.control != EE_CONTROL:
        return {}
    rows = np.asarray(first_chunk.actions, np.float64)[:, :3]
    ref = np.asarray(expert_rows, np.float64)[:, :3]
    ref = ref[np.minimum(np.arange(len(rows)), len(ref) - 1)]  # the expert holds its last target
    return {"action_error": round(float(np.linalg.norm(rows - ref, axis=1).mean()), 6),
            "action_error_hold": round(float(np.linalg.norm(np.asarray(start_position, np.float64)[None] - ref,
                                                            axis=1).mean()), 6)}
