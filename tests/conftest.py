import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def pickcube_render():
    from tasks.base import TaskOptions
    from tasks.maniskill.tasks import PickCube

    task = PickCube(TaskOptions(render=True))
    yield task
    task.close()


@pytest.fixture(scope="session")
def lift_render():
    from tasks.base import TaskOptions
    from tasks.robosuite.tasks import Lift

    task = Lift(TaskOptions(render=True))
    yield task
    task.close()


def harness_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "harness.cli", *args]


@pytest.fixture(scope="session")
def lift_state():
    """robosuite Lift without cameras (state only: fast)."""
    from tasks.base import TaskOptions
    from tasks.robosuite.tasks import Lift

    task = Lift(TaskOptions())
    yield task
    task.close()
