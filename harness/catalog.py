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

TASKS.register("maniskill/PickCube", "tasks.maniskill.adapter:PickCube")
TASKS.register("robosuite/Lift", "tasks.robosuite.adapter:Lift")

for _path in sorted(SUITE_DIR.glob("*.yaml")):
    SUITES.register(_path.stem, _path)  # a Path, not a "module:attr" string: nothing to import
