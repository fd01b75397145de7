import numpy as np

from harness.core.api import Episode, Observation, TaskSpec
from methods.reference.random_policy import RandomConfig, RandomMethod


def spec(dim=4):
    return TaskSpec(name="t", simulator="s", robot="r", instruction="i", horizon=10, control="c",
                    action_dim=dim, action_low=-np.ones(dim, np.float32), action_high=np.ones(dim, np.float32),
                    control_dt=0.05, proprio_dim=2, image_size=(8, 8))


def obs():
    return Observation(proprio=np.zeros(2, np.float32), instruction="i")


def test_random_policy_depends_only_on_the_episode_seed():
    m = RandomMethod(RandomConfig(chunk=3))
    a = [m.policy(spec(), Episode(7)).act(obs()).actions for _ in range(2)]
    b = m.policy(spec(), Episode(8)).act(obs()).actions
    assert a[0].shape == (3, 4) and np.array_equal(a[0], a[1]) and not np.array_equal(a[0], b)
    assert (np.abs(a[0]) <= 1).all()


def test_policies_are_fresh_per_episode():
    m = RandomMethod()
    p1, p2 = m.policy(spec(), Episode(1)), m.policy(spec(), Episode(1))
    assert p1 is not p2 and p1.rng is not p2.rng


def test_replaying_the_same_actions_reproduces_the_episode(lift_render):
    task = lift_render
    rng = np.random.default_rng(3)
    actions = rng.uniform(task.spec.action_low, task.spec.action_high, size=(15, task.spec.action_dim))
    finals = []
    for _ in range(2):
        task.reset(100007)
        for a in actions:
            r = task.step(a)
        finals.append((r.obs.proprio, r.obs.rgb))
    assert np.array_equal(finals[0][0], finals[1][0]) and np.array_equal(finals[0][1], finals[1][1])


def test_expert_replays_its_plan_in_the_episode_environment():
    """The ManiSkill expert plans in a private copy and replays; the replay must succeed."""
    from harness.episode import WorkerState, run_unit
    from harness.runner import RunOptions, plan

    units = [u for u in plan(RunOptions(suite="smoke", profile="ci")).units
             if u.method == "expert" and u.task == "maniskill/PickCube"]
    state = WorkerState()
    try:
        recs = [run_unit(u, state) for u in units]
    finally:
        state.close()
    assert all(r["success"] for r in recs)
    assert all(r["policy_info"]["plan_error"] is None and r["policy_info"]["plan_steps"] > 0 for r in recs)
