"""RoboCasa365: the paper's 15 tasks by name, for users who have robocasa and its kitchen assets.

Neither can be had on this project's machines (robocasa needs robosuite's master branch and about
10 GB of downloaded kitchens), so these tasks say exactly what is missing, before any work starts,
and a suite can continue without them (`harness run --skip-unavailable`).
"""

from __future__ import annotations

from typing import ClassVar

from harness.core.errors import SimulatorUnavailable
from tasks.base import Task

SEEN = ["CloseBlenderLid", "CloseToasterOvenDoor", "OpenCabinet", "OpenDrawer", "PickPlaceCounterToCabinet",
        "PickPlaceCounterToStove", "PickPlaceSinkToCounter", "SlideDishwasherRack", "TurnOnElectricKettle",
        "TurnOnSinkFaucet"]
UNSEEN = ["CloseCabinet", "CloseDishwasher", "CoffeeServeMug", "OpenDishwasher", "SlideOvenRack"]
HOW_TO_GET = ("install robocasa from source on robosuite's master branch (robosuite 1.5.2 fails: "
              "'ManipulationEnv.__init__() got an unexpected keyword argument load_model_on_init'), then "
              "download the kitchen assets (about 10 GB): python -m robocasa.scripts.download_kitchen_assets")


def robocasa_missing() -> str | None:
    """What is missing for RoboCasa365, or None when it can run."""
    try:
        import robocasa
    except ImportError:
        return "the robocasa package is not installed; " + HOW_TO_GET
    from pathlib import Path

    assets = Path(robocasa.__file__).parent / "models" / "assets"
    if not (assets / "textures").is_dir() or not any((assets / "objects").glob("*")):
        return f"robocasa's kitchen assets are not under {assets}; " + HOW_TO_GET
    return None


class RoboCasaTask(Task):
    simulator = "robocasa"
    robot = "panda-omron"
    control = "robocasa_default"
    horizon = 500
    robocasa_name: ClassVar[str]

    @classmethod
    def unavailable_reason(cls) -> str | None:
        return robocasa_missing()

    def _build(self) -> None:
        missing = robocasa_missing()
        if missing:
            raise SimulatorUnavailable(f"{self.name}: {missing}")
        raise SimulatorUnavailable(
            f"{self.name}: robocasa is installed, but its observation mapping is not wired into this "
            "harness yet (no machine here could run it to check one)")


def _make(name: str, regimes: tuple[str, ...], role: str) -> type:
    return type(name, (RoboCasaTask,), {
        "name": f"robocasa/{name}", "robocasa_name": name, "regimes": regimes,
        "instruction": f"RoboCasa365 {role} task {name}", "__module__": __name__})


for _n in SEEN:
    globals()[_n] = _make(_n, ("id", "ood-env"), "seen")
for _n in UNSEEN:
    globals()[_n] = _make(_n, ("ood-task",), "unseen")
