"""The tasks as Gymnasium environments (tasks/gym_env.py, harness/gym.py): Gymnasium's own checker on
every sim15 task in every regime (the full sweep is slow; one ManiSkill and one robosuite task per
regime kind run by default), the harness's seeds, errors, and the step semantics on a fake task."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import harness.gym as hgym
from harness.catalog import TASK_GROUPS, TASKS
from harness.core.api import Observation, TaskSpec
from harness.core.errors import ConfigError
from harness.core.registry import UnknownNameError
from tasks.base import StepResult, Task, TaskOptions
from tasks.gym_env import TaskEnv

SIZE = (32, 32)
# Each regime kind once, both simulators between them (the default run); the rest are slow
# (`-m slow`: all 25 pass, about 2 min on 2 cores).
FAST = {("maniskill/PickCube", "ood-env"), ("maniskill/PlaceCubeOnTable", "ood-task"), ("robosuite/Lift", "id")}
SWEEP = [(n, r) for n in TASK_GROUPS["sim15"] for r in TASKS.get(n).regimes]
# The checker's advice that does not apply: depth, xyz and proprio are unbounded by nature, and
# ManiSkill's joint-position actions are in radians, not [-1, 1].
ADVISORY = ("This is probably too high", "This is probably too low", "we recommend using a symmetric and normalized")


def _check(env: gymnasium.Env) -> None:
    """check_env on the raw env (gymnasium.make gave it its spec, so the checker also asserts seeded
    determinism and rebuilds it per render mode); its warnings (an observation outside its space,
    say) fail the test, but for the advisory ones."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    problems = [str(w.message) for w in caught if "WARN" in str(w.message)
                and not any(a in str(w.message) for a in ADVISORY)]
    assert not problems, problems


@pytest.mark.parametrize("name,regime", [pytest.param(n, r, marks=() if (n, r) in FAST else pytest.mark.slow)
                                         for n, r in SWEEP])
def test_gymnasium_checker_passes(name, regime):
    env = hgym.make(name, regime=regime, image_size=SIZE, render_mode="rgb_array")
    try:
        _check(env)
    finally:
        env.close()


def test_the_sweep_covers_sim15_in_every_regime():
    assert len(SWEEP) == 25 and FAST <= set(SWEEP)
    assert {r for _, r in FAST} == {"id", "ood-env", "ood-task"}


@pytest.mark.parametrize("name", [pytest.param("maniskill/PickCube", marks=pytest.mark.slow), "robosuite/Lift"])
def test_ee_pose_control_passes_the_checker(name):
    env = hgym.make(name, control="ee_pose", image_size=SIZE)
    try:
        assert env.action_space.shape == (7,)
        _check(env)
    finally:
        env.close()


@pytest.mark.parametrize("name,regime", [("maniskill/PickCube", "ood-env"), ("robosuite/Lift", "id")])
def test_seeds_are_the_harness_seeds(name, regime):
    """make(name, regime, seed) starts the harness's episode of that seed, the same every time; an
    unseeded reset then draws the next seed reproducibly, below the test seeds."""
    first = []
    for _ in range(2):
        env = hgym.make(name, regime=regime, seed=100003, image_size=SIZE)
        obs, info = env.reset()
        assert info["seed"] == 100003 and info["regime"] == regime
        first.append((obs, env.reset()[1]["seed"]))
        env.close()
    (a, seed_a), (b, seed_b) = first
    assert all(np.array_equal(a[k], b[k]) for k in a) and seed_a == seed_b and 0 <= seed_a < 100_000
    task = TASKS.get(name)(TaskOptions(render=True, image_size=SIZE, regime=regime))
    ref = task.reset(100003)
    task.close()
    assert np.array_equal(a["rgb"], ref.rgb) and np.array_equal(a["proprio"], ref.proprio)
    assert np.array_equal(a["depth"], ref.depth) and a["instruction"] == ref.instruction


def test_unknown_task_names_near_matches():
    with pytest.raises(UnknownNameError, match="maniskill/PickCube"):
        hgym.make("maniskill/PickCub")


def test_unsupported_regime_names_the_choices():
    with pytest.raises(ConfigError, match=r"\['id', 'ood-env'\]"):
        hgym.make("maniskill/PickCube", regime="ood-task")
    with pytest.raises(ConfigError, match=r"\['ood-task'\]"):
        hgym.make("robosuite/StackSwap", regime="id")
    with pytest.raises(ConfigError, match="ee_pose"):
        hgym.make("robosuite/Lift", control="joint_velocity")


def test_sim15_is_registered_with_gymnasium():
    ids = hgym.register_envs()
    assert len(ids) == 15 and all(i in gymnasium.registry for i in ids)
    assert hgym.gym_id("maniskill/PickCube") == "pointaction_bench/maniskill-PickCube-v4"
    env = gymnasium.make("pointaction_bench/robosuite-Lift-v2", image_size=SIZE)
    try:
        obs, info = env.reset(seed=7)
        assert isinstance(env.unwrapped, TaskEnv) and info["regime"] == "id" and obs in env.observation_space
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs["rgb"].shape == (*SIZE, 3) and reward == 0.0 and not (terminated or truncated)
    finally:
        env.close()


# -- the step semantics, on a task without a simulator ----------------------------------------------
class FakeTask(Task):
    """Succeeds once the sum of its actions passes 2; one pixel has no depth return."""

    name, simulator, robot, control = "fake/Reach", "fake", "none", "joint_delta"
    instruction, horizon, regimes = "reach the goal", 5, ("id", "ood-env")

    def _build(self) -> None:
        h, w = self.options.image_size
        self._spec = TaskSpec(name=self.name, simulator=self.simulator, robot=self.robot,
                              instruction=self.instruction, horizon=self.horizon, control=self.control,
                              action_dim=2, action_low=np.full(2, -1, np.float32),
                              action_high=np.full(2, 1, np.float32), control_dt=0.05, proprio_dim=2,
                              image_size=(h, w))
        self.closed = 0

    @property
    def spec(self) -> TaskSpec:
        return self._spec

    def _obs(self) -> Observation:
        h, w = self.options.image_size
        depth = np.ones((h, w), np.float32)
        depth[0, 0] = 0.0
        xyz = np.ones((h, w, 3), np.float32)
        xyz[0, 0] = np.nan  # what depth_to_xyz puts where there is no return
        return Observation(proprio=self.state.copy(), instruction=self.instruction,
                           rgb=np.full((h, w, 3), self.seed % 256, np.uint8), depth=depth, xyz=xyz,
                           robot_mask=np.zeros((h, w), bool))

    def reset(self, seed: int) -> Observation:
        self.seed, self.state = seed, np.zeros(2, np.float32)
        return self._obs()

    def step(self, action: np.ndarray, observe: bool = True) -> StepResult:
        self.last_action = self.check_action(action)
        self.state = self.state + self.last_action
        return StepResult(self._obs(), bool(self.state.sum() > 2))

    def close(self) -> None:
        self.closed += 1


def test_sparse_reward_terminates_on_success():
    env = TaskEnv(FakeTask, image_size=(4, 4))
    env.reset(seed=3)
    out = [env.step(np.array([1.0, 1.0])) for _ in range(2)]
    assert [o[1:4] for o in out] == [(0.0, False, False), (1.0, True, False)] and out[1][4]["success"]


def test_truncated_at_the_horizon_and_clipped():
    env = TaskEnv(FakeTask, image_size=(4, 4))
    env.reset(seed=3)
    for step in range(1, 6):
        obs, reward, terminated, truncated, info = env.step(np.array([5.0, -5.0]))  # clipped to [1, -1]
        assert np.array_equal(env.task.last_action, [1, -1]) and info["steps"] == step
        assert not terminated and truncated == (step == 5)
    with pytest.raises(ValueError, match="2 finite values"):
        env.step(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="2 finite values"):
        env.step(np.zeros(3))


def test_no_return_is_zero_in_xyz_and_unseeded_resets_are_reproducible():
    env = TaskEnv(FakeTask, image_size=(4, 4), render_mode="rgb_array")
    obs, _ = env.reset(seed=11)
    assert np.isfinite(obs["xyz"]).all() and (obs["xyz"][0, 0] == 0).all() and obs["depth"][0, 0] == 0
    assert obs in env.observation_space and env.metadata["render_fps"] == 20
    assert np.array_equal(env.render(), obs["rgb"])
    seeds = [env.reset()[1]["seed"] for _ in range(3)]
    env.reset(seed=11)
    assert [env.reset()[1]["seed"] for _ in range(3)] == seeds and all(0 <= s < 100_000 for s in seeds)
    env.close()
    env.close()
    assert env.task.closed == 1
    with pytest.raises(gymnasium.error.ResetNeeded):
        TaskEnv(FakeTask).step(np.zeros(2))
