"""Regimes: ood-env changes the look (deterministically per seed), never the physics."""

import numpy as np
import pytest

from tasks.base import TaskOptions
from tasks.regimes import OOD_COLOURS, ood_appearance


def test_appearance_is_a_function_of_the_seed():
    assert ood_appearance(5) == ood_appearance(5)
    looks = {ood_appearance(s) for s in range(50)}
    assert len(looks) > 20
    for look in looks:
        assert {look.table, look.floor, look.walls} <= set(OOD_COLOURS) and look.light_scale != 1.0


from harness.catalog import SIM15_SEEN  # noqa: E402


@pytest.mark.parametrize("name", SIM15_SEEN)
def test_ood_env_frames_differ_visibly_from_id(name):
    from harness.catalog import TASKS

    cls = TASKS.get(name)
    a = cls(TaskOptions(render=True, regime="id", image_size=(64, 64))).reset(100003)
    b = cls(TaskOptions(render=True, regime="ood-env", image_size=(64, 64))).reset(100003)
    diff = np.abs(a.rgb.astype(float) - b.rgb.astype(float)).mean(axis=(0, 1))
    assert diff.max() > 20, f"mean colour changed by only {diff}"
    hist = lambda img: np.histogram(img, bins=16, range=(0, 255))[0] / img.size  # noqa: E731
    assert np.abs(hist(a.rgb) - hist(b.rgb)).sum() > 0.3
    # Same initial state: the regime changes appearance only.
    assert np.array_equal(a.proprio, b.proprio) and np.allclose(a.depth, b.depth, atol=2e-3)


def test_preview_writes_a_side_by_side_picture(tmp_path):
    from harness.preview import preview_regimes

    paths = preview_regimes(["robosuite/Lift", "robosuite/StackSwap"], tmp_path / "artifacts" / "regimes",
                            seed=100003, size=64)
    assert len(paths) == 1 and paths[0].stat().st_size > 1000  # the unseen task has no ood-env


def test_unseen_tasks_run_only_in_ood_task():
    from harness.catalog import SIM15_SEEN, SIM15_UNSEEN, TASKS

    assert len(SIM15_SEEN) == 10 and len(SIM15_UNSEEN) == 5
    for n in SIM15_SEEN:
        assert TASKS.get(n).regimes == ("id", "ood-env")
    for n in SIM15_UNSEEN:
        assert TASKS.get(n).regimes == ("ood-task",)
    from harness.core.errors import ConfigError

    with pytest.raises(ConfigError, match="does not support regime 'id'"):
        TASKS.get("robosuite/StackSwap")(TaskOptions(regime="id"))
