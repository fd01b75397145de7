"""The harness's tasks as Gymnasium environments (tasks/gym_env.py), by registry name, and registered
with Gymnasium: importing this module registers every sim15 task.

Gymnasium id of a task: "pointaction_bench/<simulator>-<Task>-v<Task.version>", e.g.
"maniskill/PickCube" -> "pointaction_bench/maniskill-PickCube-v4" ("@robot" becomes "-robot"). The
version is the task's own: it changes exactly when the adapter's episode outcomes do.

    env = harness.gym.make("maniskill/PickCube", regime="ood-env", seed=100000)
    env = gymnasium.make("harness.gym:pointaction_bench/robosuite-Lift-v2", regime="id")
"""

from __future__ import annotations

from typing import Any

import gymnasium

from harness.catalog import TASK_GROUPS, TASKS
from harness.core.errors import ConfigError
from harness.suite import Seeds
from tasks.gym_env import TaskEnv

NAMESPACE = "pointaction_bench"


def gym_id(name: str) -> str:
    """The Gymnasium id of a registered task (an unknown name raises with near matches)."""
    env_id = f"{NAMESPACE}/{name.replace('/', '-').replace('@', '-')}-v{TASKS.get(name).version}"
    if gymnasium.envs.registration.ENV_ID_RE.fullmatch(env_id) is None:
        raise ConfigError(f"task {name!r} has no valid Gymnasium id ({env_id!r})")
    return env_id


def build_env(name: str, **kwargs: Any) -> TaskEnv:
    """Gymnasium's entry point of every id here: `name`'s TaskEnv; kwargs go to TaskEnv."""
    return TaskEnv(TASKS.get(name), **kwargs)


def register_env(name: str) -> str:
    """Register one task with Gymnasium (once); returns its id."""
    env_id = gym_id(name)
    if env_id not in gymnasium.registry:
        # No max_episode_steps: the env truncates at the task's horizon itself. Unseeded resets stay
        # below the suites' default test seeds, so a training loop never meets an evaluation episode.
        gymnasium.register(id=env_id, entry_point="harness.gym:build_env",
                           kwargs={"name": name, "seed_range": (Seeds().train_start, Seeds().test_start)})
    return env_id


def register_envs(names: list[str] | None = None) -> list[str]:
    """Register the sim15 tasks (or `names`) with Gymnasium; returns their ids."""
    return [register_env(n) for n in (names if names is not None else TASK_GROUPS["sim15"])]


def make(name: str, regime: str | None = None, seed: int | None = None, **kwargs: Any) -> gymnasium.Env:
    """`gymnasium.make` of a task by its registry name. `regime`: one of the task's regimes (default its
    first); `seed`: the first episode's seed; kwargs: image_size=(64, 64), control=None (native) or
    "ee_pose", render_mode=None or "rgb_array", and gymnasium.make's own."""
    env_id = register_env(name)
    given = {k: v for k, v in (("regime", regime), ("seed", seed)) if v is not None}
    return gymnasium.make(env_id, **given, **kwargs)


register_envs()
