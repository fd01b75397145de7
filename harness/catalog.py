"""The built-in registries: methods, tasks, suites. Entries are lazy; plugins join via entry points."""

from __future__ import annotations

from pathlib import Path

from harness.core.api import Method
from harness.core.registry import Registry
from tasks.base import Task

SUITE_DIR = Path(__file__).parent / "suites"
CORPUS_DIR = Path(__file__).parent / "corpora"


def _is_suite_file(obj) -> bool:
    return isinstance(obj, (str, Path)) and Path(obj).is_file() and Path(obj).suffix in (".yaml", ".yml")


METHODS: Registry[type[Method]] = Registry("method", base=Method, entry_point_group="harness.methods")
TASKS: Registry[type[Task]] = Registry("task", base=Task, entry_point_group="harness.tasks")
SUITES: Registry[Path] = Registry("suite", check=_is_suite_file, entry_point_group="harness.suites")
CORPORA: Registry[Path] = Registry("corpus", check=_is_suite_file, entry_point_group="harness.corpora")

METHODS.register("random", "methods.reference.random_policy:RandomMethod")
METHODS.register("expert", "methods.reference.expert:ExpertMethod")
METHODS.register("pointaction", "methods.pointaction.method:PointActionMethod")
METHODS.register("groot-like", "methods.vla.groot_like:GrootLikeMethod")  # stand-in: GR00T N1's structure, trained here
METHODS.register("pi-like", "methods.vla.pi_like:PiLikeMethod")  # stand-in: pi0's structure, trained here
METHODS.register("vpp", "methods.vpp.method:VPPMethod")  # stand-in: VPP's decoupled video-action structure
METHODS.register("cosmos-policy", "methods.cosmos_policy.method:CosmosPolicyMethod")  # stand-in: Cosmos Policy's
METHODS.register("openpi-remote", "methods.remote.openpi:OpenpiRemoteMethod")  # a running openpi server
METHODS.register("groot-remote", "methods.remote.groot:GrootRemoteMethod")  # a running GR00T server
# The 4D-generation baselines (methods/gen4d/; the gen4d suite): world models, each a stand-in but persistence.
METHODS.register("persistence", "methods.gen4d.persistence:PersistenceMethod")  # the floor: frame 0 repeated
METHODS.register("rgb-video", "methods.gen4d.rgb_video:RGBVideoMethod")  # stand-in: LVP / Wan 2.1's role
METHODS.register("cascade-depth", "methods.gen4d.cascade:CascadeDepthMethod")  # stand-in: post-hoc depth cascades
METHODS.register("generic-4d", "methods.gen4d.generic:Generic4DMethod")  # stand-in: 4DNeX's role
METHODS.register("rgbd-joint", "methods.gen4d.rgbd:RGBDJointMethod")  # stand-in: TesserAct's RGB-D(N) role

# sim15: the paper's protocol (10 seen tasks, 5 unseen ones) on the simulators that run here.
SIM15_SEEN = ["maniskill/PickCube", "maniskill/StackCube", "maniskill/PushCube", "maniskill/PullCube",
              "maniskill/LiftPegUpright", "maniskill/PullCubeTool", "robosuite/Lift", "robosuite/Stack",
              "robosuite/PickPlaceCan", "robosuite/PickPlaceBread"]
SIM15_UNSEEN = ["maniskill/PlaceCubeOnTable", "maniskill/StackCubeSwap", "robosuite/StackSwap",
                "robosuite/PickPlaceCanOtherBin", "robosuite/LiftBread"]
for _name in SIM15_SEEN + SIM15_UNSEEN:
    _sim, _cls = _name.split("/")
    TASKS.register(_name, f"tasks.{_sim}.tasks:{_cls}")
# Other arms (tasks/robosuite/tasks.py): Sawyer (second pretraining arm), XArm7 and Kinova3 (unseen).
EMBODIMENTS = {
    "sawyer": ["robosuite/Lift@sawyer", "robosuite/Stack@sawyer", "robosuite/StackSwap@sawyer"],
    "xarm7": ["robosuite/Lift@xarm7", "robosuite/Stack@xarm7", "robosuite/PickPlaceBread@xarm7"],
    "kinova3": ["robosuite/Lift@kinova3", "robosuite/Stack@kinova3", "robosuite/PickPlaceBread@kinova3"],
}
_CLASS_SUFFIX = {"sawyer": "Sawyer", "xarm7": "XArm7", "kinova3": "Kinova3"}
for _robot, _names in EMBODIMENTS.items():
    for _name in _names:
        _base = _name.split("/")[1].split("@")[0]
        TASKS.register(_name, f"tasks.robosuite.tasks:{_base}{_CLASS_SUFFIX[_robot]}")
# The pretraining corpus's tasks (harness/corpora/sim-pretrain.yaml): scenes sim15 does not use, on the
# Panda and the Sawyer. Recorded as video for pretraining only; no suite evaluates them.
CORPUS_TASKS = {"maniskill/PlaceSphere": "tasks.maniskill.tasks:PlaceSphere",
                "maniskill/StackPyramid": "tasks.maniskill.tasks:StackPyramid",
                "maniskill/PlugCharger": "tasks.maniskill.tasks:PlugCharger",
                "robosuite/PickPlaceMilk": "tasks.robosuite.tasks:PickPlaceMilk",
                "robosuite/PickPlaceMilk@sawyer": "tasks.robosuite.tasks:PickPlaceMilkSawyer"}
for _name, _target in CORPUS_TASKS.items():
    TASKS.register(_name, _target)
# RoboCasa365, the paper's own tasks: runnable only where robocasa and its assets are installed.
from tasks.robocasa.adapter import SEEN as _RC_SEEN, UNSEEN as _RC_UNSEEN  # noqa: E402  (no simulator import)

for _n in _RC_SEEN + _RC_UNSEEN:
    TASKS.register(f"robocasa/{_n}", f"tasks.robocasa.adapter:{_n}")
# Task groups a suite may name instead of listing tasks.
TASK_GROUPS = {"sim15/seen": SIM15_SEEN, "sim15/unseen": SIM15_UNSEEN, "sim15": SIM15_SEEN + SIM15_UNSEEN,
               **{f"embodiment/{r}": names for r, names in EMBODIMENTS.items()},
               "embodiments": [n for names in EMBODIMENTS.values() for n in names],
               "robocasa365/seen": [f"robocasa/{n}" for n in _RC_SEEN],
               "robocasa365/unseen": [f"robocasa/{n}" for n in _RC_UNSEEN]}

for _path in sorted(SUITE_DIR.glob("*.yaml")):
    SUITES.register(_path.stem, _path)  # a Path, not a "module:attr" string: nothing to import
for _path in sorted(CORPUS_DIR.glob("*.yaml")):
    CORPORA.register(f"corpus/{_path.stem}", _path)
