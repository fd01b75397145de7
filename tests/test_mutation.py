"""Mutation tests: deliberately broken methods run through `make regression`'s own path
(harness.regression.run_regression: the suite's ci profile, then `harness check` against the committed
reference) must fail it. A reference that passed them would guard nothing.

The PointAction mutant needs the ablation's tiny parts: `make regression` runs this module's
`regression`-marked tests right after the reference runs, so they find the parts in results/cache and
only evaluate (run alone, they train them first)."""

from contextlib import ExitStack, contextmanager

import numpy as np
import pytest

from harness.catalog import METHODS
from harness.core.api import ActionChunk, Episode, Policy, TaskSpec
from harness.regression import RegressionOptions, run_regression
from methods.pointaction.method import PointActionMethod
from methods.reference.expert import ExpertMethod


@contextmanager
def registered_as(name: str, cls: type):
    """`cls` takes the place of method `name` for the block (the registry entry, as a plugin would)."""
    original = METHODS.get(name)
    METHODS.unregister(name)
    METHODS.register(name, cls, origin="mutation test")
    try:
        yield
    finally:
        METHODS.unregister(name)
        METHODS.register(name, original)


class StandStill(Policy):
    """Does nothing: holds the arm where it is (OSC: no motion; joint control: the current joints)."""

    def __init__(self, task: TaskSpec) -> None:
        self.task = task

    def act(self, obs):
        if self.task.control == "pd_joint_pos":
            row = np.r_[obs.proprio[:7], 1.0]
        else:
            row = np.zeros(self.task.action_dim)
        return ActionChunk(np.asarray(row, np.float32)[None], self.task.control, self.task.control_dt)


class IdleExpert(ExpertMethod):
    """The expert, broken: it does nothing."""

    def policy(self, task: TaskSpec, episode: Episode) -> Policy:
        return StandStill(task)


class ZeroDecoderPointAction(PointActionMethod):
    """PointAction, broken: its decoder returns zeros (the zero ee_pose chunk, in the decoder's action
    space), whatever it is shown. Everything else -- the trained parts, the world model, the episode
    -- is the real method's."""

    def load(self, directory):
        super().load(directory)
        import torch

        from methods.pointaction import action_space

        decoder = self.parts["decoder"]
        # Denormalising maps every sample to action_mean once action_std is 0: the decoder's output is
        # then that row, here the zero ee_pose (position 0, no rotation, gripper 0).
        zero = torch.as_tensor(action_space.to_decoder(np.zeros(7, np.float32)))
        decoder.action_std.zero_()
        decoder.action_mean.copy_(zero)


def constant_actions(cls: type) -> type:
    """A trained baseline (methods/vla/method.py's family), broken: its network's output is ignored, every
    chunk is the demos' mean action (its action statistics' spread set to 0), whatever it is shown."""

    class ConstantActions(cls):
        def load(self, directory):
            super().load(directory)
            self.net.action_norm.std.zero_()

    ConstantActions.__name__ = f"ConstantActions{cls.__name__}"
    return ConstantActions


BASELINES = ("vpp", "cosmos-policy", "groot-like", "pi-like")
# The baselines whose ci reference catches the mean chunk: results/reference/ci/NOTES.md says which and why.
GUARDED_BASELINES = ("VPP-like", "pi-like")


def _regression(tmp_path, suite: str):
    (result,) = run_regression(RegressionOptions(out=tmp_path / "runs", suites=(suite,)), log=lambda m: None)
    return result


def _unflagged_claims(result) -> list[str]:
    """The checks that claim they can detect a collapse, yet did not fire."""
    return [f"{c.method_entry} {c.key[3:]}: {c.detectable}" for c in result.checks
            if c.detects_collapse and not c.regression]


def test_an_expert_that_does_nothing_fails_the_smoke_regression(tmp_path):
    with registered_as("expert", IdleExpert):
        result = _regression(tmp_path, "smoke")
    assert result.failed and "[REGRESSION] Expert (scripted)" in result.report
    assert "[REGRESSION] Random" not in result.report  # the method that was not broken is not blamed
    assert not _unflagged_claims(result)
    # (the unbroken suite passes the same check: tests/test_runner.py, the smoke run against its reference)


@pytest.mark.regression
@pytest.mark.timeout(2400)  # minutes with the parts cached (make regression); trained first when run alone
def test_a_pointaction_whose_decoder_returns_zeros_fails_the_ablation_regression(tmp_path):
    with registered_as("pointaction", ZeroDecoderPointAction):
        result = _regression(tmp_path, "ablation")
    assert result.failed, "the ablation's ci reference did not detect a PointAction whose decoder returns zeros"
    lines = result.report.splitlines()
    # the oracle row (its action_error; its success too where the reference's has the power) and the
    # method as a whole (the pooled test)
    assert any(x.startswith("[REGRESSION] Oracle 4D (expert future points)") and "action_error" in x
               for x in lines), result.report
    assert any(x.startswith("[REGRESSION] pointaction [all 7 entries") for x in lines), result.report
    # and every check that says it can detect a collapse did: a decoder that ignores its input does no
    # better than the blind floor, so no row the check calls guarded may pass
    assert not _unflagged_claims(result)


@pytest.mark.regression
@pytest.mark.timeout(2400)
def test_a_broken_pointaction_and_an_idle_expert_fail_the_simulation_regression(tmp_path):
    """The simulation suite's reference guards each method it covers: both mutants in one run (the parts
    are the multi-task fit `make regression` just made), each flagged, the unbroken random row not."""
    with ExitStack() as stack:
        stack.enter_context(registered_as("pointaction", ZeroDecoderPointAction))
        stack.enter_context(registered_as("expert", IdleExpert))
        for name in BASELINES:
            stack.enter_context(registered_as(name, constant_actions(METHODS.get(name))))
        result = _regression(tmp_path, "simulation")
    assert result.failed
    lines = result.report.splitlines()
    assert any(x.startswith("[REGRESSION] Expert (scripted)") for x in lines), result.report
    assert any(x.startswith("[REGRESSION] PointAction oracle-4d") for x in lines), result.report
    assert not any(x.startswith("[REGRESSION] Random") for x in lines), result.report
    # each baseline the reference guards is flagged; the ones it cannot guard say so (results/reference/ci/NOTES.md)
    for label in GUARDED_BASELINES:
        assert any(x.startswith(f"[REGRESSION] {label}") for x in lines), (label, result.report)
    assert not _unflagged_claims(result)


def collapsed_world(cls: type) -> type:
    """A world model, broken: it runs, then its rollout collapses to mid-grey frames with every point at
    the first frame's centre (the gen4d floor `_blank`, harness/gen4d.py), whatever it generated."""
    from harness.core.api import Rollout4D, WorldModel

    class Collapsed(WorldModel):
        def __init__(self, inner) -> None:
            self.inner = inner

        def generate(self, obs, instruction, horizon, seed):
            out = self.inner.generate(obs, instruction, horizon, seed)
            pts = obs.xyz[np.isfinite(obs.xyz).all(-1)]
            xyz = None if out.xyz is None else np.broadcast_to(pts.mean(0), out.xyz.shape).astype(np.float32)
            return Rollout4D(rgb=np.full_like(out.rgb, 128), xyz=xyz)

    class CollapsedMethod(cls):
        def world_model(self):
            return Collapsed(super().world_model())

    CollapsedMethod.__name__ = f"Collapsed{cls.__name__}"
    return CollapsedMethod


WORLD_MODELS = ("persistence", "rgb-video", "rgbd-joint", "generic-4d", "cascade-depth", "pointaction")


@pytest.mark.regression
@pytest.mark.timeout(2400)
def test_collapsed_world_models_fail_the_gen4d_regression(tmp_path):
    """Every world model of the gen4d suite, collapsed, is flagged by its ci reference."""
    with ExitStack() as stack:
        for name in WORLD_MODELS:
            stack.enter_context(registered_as(name, collapsed_world(METHODS.get(name))))
        result = _regression(tmp_path, "gen4d")
    assert result.failed
    lines = result.report.splitlines()
    for label in ("Persistence", "RGB video", "RGB-D joint", "Generic 4D", "PointAction RGB + post-hoc depth",
                  "PointAction |", "PointAction (first XYZ given)"):
        assert any(x.startswith(f"[REGRESSION] {label}") for x in lines), (label, result.report)
    assert not _unflagged_claims(result)


def idle(cls: type) -> type:
    """A trained policy, broken: its episodes hold the arm still, whatever it learned."""

    class Idle(cls):
        def policy(self, task: TaskSpec, episode: Episode) -> Policy:
            super().policy(task, episode)  # the real method's checks still run
            return StandStill(task)

    Idle.__name__ = f"Idle{cls.__name__}"
    return Idle


@pytest.mark.regression
@pytest.mark.timeout(2400)
def test_an_idle_expert_and_an_idle_groot_like_fail_the_real_replay_regression(tmp_path):
    """The real-replay reference guards the methods that succeed at ci size (results/reference/ci/NOTES.md):
    the expert and groot-like, each flagged when it stops moving; the unbroken rows are not blamed."""
    with ExitStack() as stack:
        stack.enter_context(registered_as("expert", IdleExpert))
        stack.enter_context(registered_as("groot-like", idle(METHODS.get("groot-like"))))
        result = _regression(tmp_path, "real-replay")
    assert result.failed
    lines = result.report.splitlines()
    for label in ("Expert (scripted)", "groot-like"):
        assert any(x.startswith(f"[REGRESSION] {label}") for x in lines), (label, result.report)
    assert not any(x.startswith("[REGRESSION] Random") or x.startswith("[REGRESSION] pi-like") for x in lines)
    assert not _unflagged_claims(result)
