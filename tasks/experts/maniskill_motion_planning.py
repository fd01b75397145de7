"""ManiSkill's own motion-planning solutions (mplib) as an expert policy.

ManiSkill's solutions drive an environment themselves (`solve(env, seed)` resets and steps it). The
expert therefore plans in a private, camera-less copy of the task reset with the episode's seed,
records the joint-position targets the solution sends, and replays them open loop in the episode's
own environment: the CPU simulator is deterministic, so the replay reproduces the planned motion
(ManiSkill's trajectory-replay tool relies on the same property).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from harness.core.api import ActionChunk, Observation, Policy, TaskSpec
from tasks.sim_env import configure_rendering, freeze_loaded_objects



@lru_cache(maxsize=8)  # one planning copy per (task, robot) per process; reset per episode
def _planning_env(env_id: str, robot_uid: str, control: str):
    configure_rendering()
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401

    import tasks.maniskill.custom_envs  # noqa: F401

    freeze_loaded_objects()  # its rebuild on every reset collects garbage (tasks/sim_env.py)
    return gym.make(env_id, obs_mode="none", control_mode=control, sim_backend="cpu",
                    render_backend="cpu", robot_uids=robot_uid, max_episode_steps=100_000,
                    reconfiguration_freq=1)  # a plan depends on its seed alone (see tasks/maniskill/adapter.py)


def plan_actions(env_id: str, robot_uid: str, control: str, seed: int, solution: str | None = None) -> np.ndarray:
    import gymnasium as gym
    from mani_skill.examples.motionplanning.panda.run import MP_SOLUTIONS

    class Recorder(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            self.actions: list[np.ndarray] = []

        def step(self, action):
            a = action.cpu().numpy() if hasattr(action, "cpu") else action
            self.actions.append(np.asarray(a, dtype=np.float32).reshape(-1))
            return self.env.step(action)

    rec = Recorder(_planning_env(env_id, robot_uid, control))
    try:
        MP_SOLUTIONS[solution or env_id](rec, seed=int(seed))
    except Exception as e:  # a failed plan is a failed episode (the runner logs why), not a crash
        raise ExpertPlanError(f"motion planning for {env_id} seed {seed} failed: {e}") from e
    if not rec.actions:
        raise ExpertPlanError(f"motion planning for {env_id} seed {seed} produced no actions")
    return np.stack(rec.actions)


class ExpertPlanError(RuntimeError):
    pass


class MotionPlanningExpert(Policy):
    def __init__(self, task_cls, spec: TaskSpec, seed: int) -> None:
        self.task_cls = task_cls
        self.spec = spec
        self.seed = seed
        self._plan: np.ndarray | None = None
        self._cursor = 0
        self._error: str | None = None

    def reset(self, obs: Observation) -> None:
        t = self.task_cls
        self._cursor = 0
        try:
            self._plan = plan_actions(t.env_id, t.robot_uid, t.control, self.seed, t.solution)
        except ExpertPlanError as e:
            self._plan, self._error = np.zeros((0, self.spec.action_dim), np.float32), str(e)

    def episode_info(self) -> dict:
        return {"plan_steps": 0 if self._plan is None else int(len(self._plan)), "plan_error": self._error}

    def act(self, obs: Observation) -> ActionChunk:
        assert self._plan is not None, "reset() before act()"
        if self._cursor >= len(self._plan):
            # Plan exhausted (or failed): hold the last target so the episode runs to its horizon.
            hold = self._plan[-1:] if len(self._plan) else np.concatenate(
                [obs.proprio[:7], [1.0]])[None].astype(np.float32)
            return ActionChunk(hold, self.spec.control, self.spec.control_dt)
        chunk = self._plan[self._cursor:]
        self._cursor = len(self._plan)
        return ActionChunk(chunk, self.spec.control, self.spec.control_dt)
