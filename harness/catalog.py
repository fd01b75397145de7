"""The built-in registries: methods, tasks, suites. Entries are lazy; plugins join via entry points."""

from __future__ import annotations

from pathlib import Path

from harness.api import Method
from harness.registry import Registry
from tasks.base import Task

SUITE_DIR = Path(__file__).parent / "suites"


def _is_suite_file(obj) -> bool:
    return isinstance(obj, (str, Path)) and Path(obj).is_file() and Path(obj).suffix in (".yaml", ".yml")


METHODS: Registry[type[Method]] = Registry("method", base=Method, entry_point_group="harness.methods")
TASKS: Registry[type[Task]] = Registry("task", base=Task, entry_point_group="harness.tasks")
SUITES: Registry[Path] = Registry("suite", check=_is_suite_file, entry_point_group="harness.suites")

METHODS.register("random", "methods.reference.random_policy:RandomMethod")
METHODS.register("expert", "methods.reference.expert:ExpertMethod")

# sim15: the paper's protocol (10 seen tasks, 5 unseen ones) on the simulators that run here.
SIM15_SEEN = ["maniskill/PickCube", "maniskill/StackCube", "maniskill/PushCube", "maniskill/PullCube",
              "maniskill/LiftPegUpright", "maniskill/PullCubeTool", "robosuite/Lift", "robosuite/Stack",
              "robosuite/PickPlaceCan", "robosuite/PickPlaceBread"]
SIM15_UNSEEN = ["maniskill/PlaceCubeOnTable", "maniskill/StackCubeSwap", "robosuite/StackSwap",
                "robosuite/PickPlaceCanOtherBin", "robosuite/LiftBread"]
for _name in SIM15_SEEN + SIM15_UNSEEN:
    _sim, _cls = _name.split("/")
    TASKS.register(_name, f"tasks.{_sim}.tasks:{_cls}")
# Task groups a suite may name instead of listing tasks.
TASK_GROUPS = {"sim15/seen": SIM15_SEEN, "sim15/unseen": SIM15_UNSEEN, "sim15": SIM15_SEEN + SIM15_UNSEEN}

for _path in sorted(SUITE_DIR.glob("*.yaml")):
    SUITES.register(_path.stem, _path)  # a Path, not a "module:attr" string: nothing to import
