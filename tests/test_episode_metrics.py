"""The per-episode action_error and its two floors (harness/episode_metrics.py)."""

import numpy as np
import pytest

from harness.core.api import EE_CONTROL, ActionChunk
from harness.episode_metrics import action_error, blind_rows


def _chunk(positions):
    rows = np.zeros((len(positions), 7), np.float32)
    rows[:, :3] = positions
    return ActionChunk(rows, EE_CONTROL, 0.05)


def test_action_error_and_its_floors():
    expert = np.zeros((3, 7))
    expert[:, 0] = [0.0, 0.1, 0.2]  # the expert moves 10 cm a row along x, then holds its last target
    other = np.zeros((2, 7))
    other[:, 1] = [0.0, 0.2]
    blind = blind_rows([expert, other])  # held to the longest (3 rows), then averaged
    assert blind == pytest.approx(np.array([[0, 0, 0], [0.05, 0.1, 0], [0.1, 0.1, 0]]))
    # the expert's own chunk, one row longer than the expert's: the last target is held
    m = action_error(_chunk([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.2, 0, 0]]), np.zeros(3), expert, blind)
    assert m["action_error"] == 0.0
    assert m["action_error_hold"] == pytest.approx((0 + 0.1 + 0.2 + 0.2) / 4)
    blind_err = [0, np.hypot(0.05, 0.1), np.hypot(0.1, 0.1), np.hypot(0.1, 0.1)]
    assert m["action_error_blind"] == pytest.approx(np.mean(blind_err), abs=1e-6)


def test_a_chunk_in_native_control_has_no_action_error():
    native = ActionChunk(np.zeros((2, 8), np.float32), "pd_joint_pos", 0.05)
    assert action_error(native, np.zeros(3), np.zeros((3, 7)), np.zeros((3, 3))) == {}
