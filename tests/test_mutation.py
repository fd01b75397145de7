"""Mutation tests: deliberately broken methods run through `make regression`'s own path
(harness.regression.run_regression: the suite's ci profile, then `harness check` against the committed
reference) must fail it. A reference that passed them would guard nothing.

The PointAction mutant needs the ablation's tiny parts: `make regression` runs this module's
`regression`-marked tests right after the reference runs, so they find the parts in results/cache and
only evaluate (run alone, they train them first)."""

from contextlib import contextmanager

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


def _failed_suites(tmp_path, suite: str) -> list[str]:
    results = run_regression(RegressionOptions(out=tmp_path / "runs", suites=(suite,)), log=lambda m: None)
    return [r.report for r in results if r.failed]


def test_an_expert_that_does_nothing_fails_the_smoke_regression(tmp_path):
    with registered_as("expert", IdleExpert):
        reports = _failed_suites(tmp_path, "smoke")
    assert reports and "[REGRESSION] Expert (scripted)" in reports[0]
    assert "[REGRESSION] Random" not in reports[0]  # the method that was not broken is not blamed
    # (the unbroken suite passes the same check: tests/test_runner.py, the smoke run against its reference)


@pytest.mark.regression
@pytest.mark.timeout(2400)  # minutes with the parts cached (make regression); trained first when run alone
def test_a_pointaction_whose_decoder_returns_zeros_fails_the_ablation_regression(tmp_path):
    with registered_as("pointaction", ZeroDecoderPointAction):
        reports = _failed_suites(tmp_path, "ablation")
    assert reports, "the ablation's ci reference did not detect a PointAction whose decoder returns zeros"
    report = reports[0]
    for label in ("RGB Only", "XYZ Only -- Robot Only (Ours)", "Oracle 4D (expert future points)"):
        assert any(line.startswith("[REGRESSION]") and label in line for line in report.splitlines()), label
