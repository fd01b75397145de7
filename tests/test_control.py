"""The ee_pose convention: an expert's episode, expressed as ee_pose chunk steps and replayed from
the same seed through each simulator's controller, succeeds again."""

import numpy as np
import pytest

from tasks.base import TaskOptions
from tasks.control import expert_ee_chunk, replay_chunk

SEEDS = [100000, 100001, 100002]


@pytest.mark.parametrize("name", ["maniskill/PickCube", "robosuite/Lift", "robosuite/Stack"])
def test_replaying_an_experts_ee_chunk_reproduces_its_success(name):
    from harness.catalog import TASKS

    cls = TASKS.get(name)
    recorder, player = cls(TaskOptions()), cls(TaskOptions())
    for seed in SEEDS:
        chunk, ok = expert_ee_chunk(recorder, seed)
        assert ok, f"the expert itself failed on seed {seed}"
        assert chunk.shape[1] == 7 and 2 * len(chunk) <= player.spec.horizon + 1
        assert replay_chunk(player, seed, chunk), f"{name} seed {seed}: the replayed ee_pose chunk failed"


def test_chunk_rows_are_world_frame_poses():
    from harness.catalog import TASKS

    task = TASKS.get("robosuite/Lift")(TaskOptions())
    chunk, _ = expert_ee_chunk(task, SEEDS[0])
    cube = task.reset(SEEDS[0]).privileged["cube_pos"]
    # at some chunk step the gripper target is at the cube (the grasp), within 2 cm
    assert np.linalg.norm(chunk[:, :3] - cube, axis=1).min() < 0.02
    assert set(np.unique(np.sign(chunk[:, 6]))) <= {-1.0, 1.0}


def test_expert_runs_settle_past_their_first_success():
    """An expert run goes on SETTLE_STEPS control steps after its first success (so demos and the
    oracle end where the expert was going, not on the success threshold); settle=0 stops there."""
    from harness.catalog import TASKS
    from tasks.chunks import SETTLE_STEPS, expert_rollout

    task = TASKS.get("robosuite/Lift")(TaskOptions())
    cut = expert_rollout(task, SEEDS[0], settle=0)
    flags = [s.result.success for s in cut]
    assert cut.success and flags[-1] and not any(flags[:-1])
    settled = expert_rollout(task, SEEDS[0])
    n = sum(1 for _ in settled)
    assert settled.success
    assert n == min(len(flags) + SETTLE_STEPS, task.spec.horizon)
    with pytest.raises(ValueError, match="settle"):
        expert_rollout(task, SEEDS[0], settle=-1)


def test_an_expert_run_depends_on_its_seed_alone():
    """The same seed's expert run, state step by step, in a fresh task and in one that has just run
    another episode. PhysX keeps state across resets of one scene; before ManiSkill tasks rebuilt it
    on each reset, PushCube 100002 after 100007 drifted from step 44 (joints 6 mm off)."""
    from harness.catalog import TASKS
    from tasks.chunks import expert_rollout

    cls = TASKS.get("maniskill/PushCube")

    def states(task, seed):
        return np.stack([s.obs.proprio for s in expert_rollout(task, seed)])

    fresh = states(cls(TaskOptions()), 100002)
    used = cls(TaskOptions())
    states(used, 100007)
    np.testing.assert_array_equal(states(used, 100002), fresh)


def test_the_ee_converter_solves_from_the_robot_of_the_current_scene():
    """ee_pose -> joint targets by IK from the robot's current joints. Each ManiSkill reset builds a
    new scene and robot; a converter that kept the robot it was made with (a worker makes one per
    task, at its first episode) started every later episode's IK from where that first episode's
    robot was left, so joint targets, and episode lengths, depended on what the worker ran first."""
    from harness.catalog import TASKS
    from tasks.control import ee_converter

    task = TASKS.get("maniskill/PushCube")(TaskOptions())
    task.reset(100007)
    conv = ee_converter(task)
    rest = task.env.unwrapped.agent.robot.get_qpos()[0].numpy()[:7]
    for _ in range(20):  # leave this scene's robot far from any reset pose
        task.step(np.r_[rest + 0.6, 1.0].astype(np.float32), observe=False)
    obs = task.reset(100002)
    live = task.env.unwrapped.agent.robot.get_qpos()[0].numpy()
    target = conv.from_native(np.r_[live[:7], 1.0], obs) + np.r_[0.03, -0.02, 0.02, 0, 0, 0, 0]
    np.testing.assert_array_equal(conv.native(target, obs), ee_converter(task).native(target, obs))
    task.close()


def test_scene_rebuilds_free_the_old_scene_past_the_frozen_heap():
    """ManiSkill rebuilds its scene on every reset and runs a full collection for what the old one
    left in cycles; the objects loaded before the first env are frozen once (sim_env), so that
    collection walks only newer ones. The rebuilds must still free every old scene, and no reset
    may freeze again (which would keep old scenes forever)."""
    import gc

    from harness.catalog import TASKS

    task = TASKS.get("maniskill/PushCube")(TaskOptions())
    frozen = gc.get_freeze_count()
    assert frozen > 0
    task.reset(100000)
    gc.collect()
    before = len(gc.get_objects())  # tracked and not frozen
    for seed in range(100001, 100011):
        task.reset(seed)
    gc.collect()
    assert gc.get_freeze_count() == frozen
    assert len(gc.get_objects()) - before < 200  # one scene's cycles are ~220 objects: none kept
    task.close()
