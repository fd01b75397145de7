"""The method contract (harness/core/api.py) is what the harness does, and it is enforced: an incomplete
Method subclass fails when the class is made; what a policy receives and returns is checked."""

from dataclasses import dataclass

import numpy as np
import pytest

from harness.core.api import (POLICY, WORLD_MODEL, ActionChunk, Episode, Method, Observation, Policy, TaskInfo,
                              TrainRequest)
from harness.core.errors import EpisodeFault


@dataclass(frozen=True)
class Cfg:
    x: int = 1


class Still(Policy):
    def act(self, obs):
        return ActionChunk(np.zeros((1, 7), np.float32), "osc_pose_delta", 0.05)


def test_a_complete_method_is_accepted_and_a_shared_base_may_be_abstract():
    class Base(Method, abstract=True):
        def helper(self):
            return 1

    class Good(Base):
        name = "good"
        Config = Cfg
        capabilities = frozenset({POLICY})

        def policy(self, task, episode):
            return Still()

    assert Good().config == Cfg() and Good().uses_privileged() is False and Good().identity() == {}


@pytest.mark.parametrize("attrs, message", [
    ({}, "set `name`"),
    ({"name": "x"}, "set `Config` to a dataclass"),
    ({"name": "x", "Config": dict}, "set `Config` to a dataclass"),
    ({"name": "x", "Config": Cfg}, "set `capabilities`"),
    ({"name": "x", "Config": Cfg, "capabilities": {"policy"}}, "frozenset"),
    ({"name": "x", "Config": Cfg, "capabilities": frozenset({"teleport"})}, "set `capabilities`"),
    ({"name": "x", "Config": Cfg, "capabilities": frozenset({POLICY})}, "implement `policy`"),
    ({"name": "x", "Config": Cfg, "capabilities": frozenset({WORLD_MODEL})}, "implement `world_model`"),
    ({"name": "x", "Config": Cfg, "capabilities": frozenset({POLICY}), "needs_training": True,
      "policy": lambda self, t, e: Still()}, "implement `fit`"),
])
def test_an_incomplete_method_fails_when_its_class_is_made(attrs, message):
    with pytest.raises(TypeError, match="is incomplete") as err:
        type("Broken", (Method,), dict(attrs))
    assert message in str(err.value)


def test_config_fields_need_defaults():
    @dataclass(frozen=True)
    class Bare:
        lr: float

    with pytest.raises(TypeError, match=r"give every field of Bare a default.*\['lr'\]"):
        type("M", (Method,), {"name": "m", "Config": Bare, "capabilities": frozenset({POLICY}),
                              "policy": lambda self, t, e: Still()})


def test_what_the_harness_hands_a_method_is_declared_in_the_contract():
    """fit gets a TrainRequest (demos as a DemoSet, parts as a PartsCache); policy gets an Episode;
    plan-time checks get a TaskInfo: all from harness.core.api, none from the application."""
    import dataclasses
    import inspect

    assert {f.name for f in dataclasses.fields(TrainRequest)} >= {"task", "demos", "parts", "out", "seed", "log"}
    assert {f.name for f in dataclasses.fields(Episode)} == {"seed", "privileged"}
    assert list(inspect.signature(Method.policy).parameters) == ["self", "task", "episode"]
    assert list(inspect.signature(Method.fit).parameters) == ["self", "request"]
    assert {"has_expert", "regimes"} <= {f.name for f in dataclasses.fields(TaskInfo)}
    assert inspect.isabstract(Policy) and Still().episode_info() == {}


def test_a_policy_must_be_a_policy_and_return_action_chunks(lift_state):
    from tasks.rollout import Rollout

    class NotAPolicy:
        def reset(self, obs):
            pass

        def act(self, obs):
            return np.zeros((1, 7))

    # not a Policy: the episode fails with policy_error (issue 34), never an episode stepped by it
    with pytest.raises(EpisodeFault, match="is not a harness.core.api.Policy") as e:
        Rollout(lift_state, NotAPolicy, 100000).run()
    assert e.value.reason == "policy_error"

    class ArrayPolicy(Policy):
        def act(self, obs):
            return np.zeros((1, 7))

    with pytest.raises(EpisodeFault, match="returned ndarray, not an ActionChunk") as e:
        Rollout(lift_state, ArrayPolicy, 100000).run()
    assert e.value.reason == "bad_action"

    class WrongControl(Policy):
        def act(self, obs):
            return ActionChunk(np.zeros((1, 7), np.float32), "pd_joint_pos", 0.05)

    with pytest.raises(EpisodeFault, match="executes 'osc_pose_delta'") as e:
        Rollout(lift_state, WrongControl, 100000).run()
    assert e.value.reason == "bad_action"


def test_only_privileged_methods_get_privileged_access(tmp_path):
    """The expert is given the harness's expert through Episode.privileged; random is given nothing."""
    from harness.episode import WorkerState, run_unit
    from harness.runner import RunOptions, plan

    seen = {}
    from methods.reference.random_policy import RandomMethod

    class Spy(RandomMethod):
        def policy(self, task, episode):
            seen["privileged"] = episode.privileged
            return super().policy(task, episode)

    units = [u for u in plan(RunOptions(suite="smoke", profile="ci", results_dir=tmp_path)).units
             if u.task == "robosuite/Lift" and u.seed == 100000]
    state = WorkerState()
    try:
        expert = next(u for u in units if u.method == "expert")
        rec = run_unit(expert, state)
        assert rec["success"]
        random_unit = next(u for u in units if u.method == "random")
        state.methods[(random_unit.config_hash, random_unit.checkpoint)] = Spy()
        run_unit(random_unit, state)
        assert seen["privileged"] is None
    finally:
        state.close()
    with pytest.raises(ValueError, match="privileged access"):
        from methods.reference.expert import ExpertMethod

        ExpertMethod().policy(None, Episode(1))
