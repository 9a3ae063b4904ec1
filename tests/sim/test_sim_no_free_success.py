"""No sub-task is awarded for doing nothing, for flailing, or for operating the wrong valve.

Regression for a REDUCED study in which policies trained for 30 steps "opened the hot valve" on
most episodes: their arm knocked the free levers open, and the old predicate only read the angle.
"""

import numpy as np
import pytest

from selvla.sim import TASK_NAMES
from selvla.sim.env import WorkCellEnv
from selvla.sim.tasks.valve_operation import OPEN_ENOUGH

SEEDS = (100000, 100001, 100002)

KNOCKING_SEEDS = (100002, 100010, 100021)
"""Seeds whose uniform-random rollout (rng seeded with the env seed) ends with the hot lever
knocked past OPEN_ENOUGH without a grip: the case the predicate must not count. (Re-picked when
the gripper became binary: 12 of seeds 100000..100059 knock it, none scores a sub-task.)"""


def _rollout(env, seed, policy):
    """Step `policy(t, obs)` for the env's max_steps; sub-task name → achieved at any step."""
    obs, info = env.reset(seed=seed)
    seen = {name: bool(ok) for name, ok in info["subtask_success"].items()}
    for t in range(env.max_steps):
        obs, _, terminated, truncated, info = env.step(policy(t, obs))
        for name, ok in info["subtask_success"].items():
            seen[name] |= bool(ok)
        if terminated or truncated:
            break
    return seen


@pytest.mark.parametrize("name", TASK_NAMES)
def test_holding_the_reset_pose_achieves_nothing(name):
    env = WorkCellEnv(name, views=())
    for seed in SEEDS:
        hold = None

        def policy(t, obs):
            nonlocal hold
            if hold is None:
                hold = obs["agent_pos"].copy()
            return hold

        seen = _rollout(env, seed, policy)
        assert not any(seen.values()), f"{name} seed {seed}: do-nothing achieved {seen}"


def test_random_actions_that_knock_the_hot_lever_open_do_not_count():
    env = WorkCellEnv("valve_operation", views=())
    low, high = env.action_space.low, env.action_space.high
    for seed in KNOCKING_SEEDS:
        rng = np.random.default_rng(seed)
        seen = _rollout(env, seed, lambda t, obs, rng=rng: rng.uniform(low, high))
        task = env.task
        knocked = env.data.qpos[task._hinge[task.hot]]
        assert knocked >= OPEN_ENOUGH, f"seed {seed} no longer knocks the lever; pick new seeds"
        assert not any(seen.values()), f"seed {seed}: random actions achieved {seen}"


def test_the_expert_opening_the_wrong_valve_scores_no_valve_subtask():
    env = WorkCellEnv("valve_operation", views=())
    seed = SEEDS[0]
    env.reset(seed=seed)
    true_hidden = env.hidden_value
    # Same layout, the other hose hot: the expert turns the valve that is truly cold.
    env.reset(seed=seed, options={"hidden_value": 1 - true_hidden})
    for _ in range(env.max_steps):
        _, _, terminated, truncated, _ = env.step(env.expert_action())
        if terminated or truncated:
            break
    task = env.task
    assert env.data.qpos[task._hinge[task.hot]] >= OPEN_ENOUGH  # it did turn a valve
    # Score the final state against the true hot side (its events were latched for the wrong
    # valve, so they are forgotten).
    task.hot, task.other = task.other, task.hot
    task.reset_score()
    assert task.subtask_success(env.model, env.data) == {
        "hot_valve_open": False,
        "other_valve_closed": False,
        "button_held": True,
    }


def test_pressing_the_button_without_turning_a_valve_earns_only_button_held():
    env = WorkCellEnv("valve_operation", views=())
    env.reset(seed=SEEDS[1])
    expert = env.expert
    # Drop grasping, rotating and releasing: the expert visits the lever, then presses.
    expert.stages = [
        s for s in expert.stages if s.phase not in ("grasping", "rotating", "releasing")
    ]
    info = {}
    for _ in range(env.max_steps):
        _, _, _, truncated, info = env.step(env.expert_action())
        if truncated:
            break
    assert info["subtask_success"] == {
        "hot_valve_open": False,
        "other_valve_closed": False,
        "button_held": True,
    }
