"""Recovery demonstrations: the early close holds the arm with the gripper closed above a
grasp, the recovering expert's labels say open and go on, and the episode still succeeds."""

import numpy as np
import pytest

from selvla.core.constants import GRIPPER
from selvla.core.errors import InvalidValueError
from selvla.sim import EarlyClose, make_env, robot, run_expert
from selvla.sim.early_close import HEIGHT_M, HOLD_STEPS


def _recorded(env, actor):
    """(episode, executed actions float[T, 7], tool-to-goal distance before each step)."""
    executed, distances = [], []
    step = env.step

    def recording_step(action):
        executed.append(np.array(action))
        return step(action)

    def recording_actor(observation, expert_action):
        tcp = env.data.site(robot.TCP_SITE).xpos
        distances.append(float(np.linalg.norm(tcp - env.expert.goal_pos)))
        return actor(observation, expert_action)

    env.step = recording_step
    episode = run_expert(env.task_spec.name, 2, env=env, actor=recording_actor)
    return episode, np.stack(executed), np.array(distances)


@pytest.mark.parametrize("task", ["battery_sorting", "valve_operation"])
def test_every_first_grasp_is_preceded_by_a_held_close_that_the_labels_undo(task):
    env = make_env(task, views=(), expert="recovering").unwrapped
    grasps = sum(
        1
        for before, after in zip(env.task.plan(), env.task.plan()[1:], strict=False)
        if before.goal is not None and before.gripper < 0.5 and after.goal is None
        and after.gripper >= 0.5
    )  # fmt: skip
    actor = EarlyClose(env, 1.0, np.random.default_rng(0))
    episode, executed, distance = _recorded(env, actor)

    held = (executed[:, GRIPPER] >= 0.5) & (episode.action[:, GRIPPER] < 0.5)
    starts = np.flatnonzero(np.diff(held.astype(int), prepend=0) == 1)
    assert len(starts) == grasps  # one early close per object, none on the retries
    for start in starts:
        hold = slice(start, start + HOLD_STEPS)
        assert np.all(held[hold])  # closed while the expert's label says open
        assert np.all(executed[hold, :GRIPPER] == executed[start, :GRIPPER])  # the arm stands still
        assert HEIGHT_M[0] - 0.01 < distance[start] < HEIGHT_M[1]  # above the grasp
    assert all(episode.success.values())  # the expert recovers


def test_without_an_early_close_the_episode_is_the_experts_own():
    env = make_env("wire_selection", views=(), expert="recovering").unwrapped
    actor = EarlyClose(env, 0.0, np.random.default_rng(0))
    perturbed = run_expert("wire_selection", 3, env=env, actor=actor)
    clean = run_expert("wire_selection", 3, env=make_env("wire_selection", views=()).unwrapped)
    assert np.array_equal(perturbed.action, clean.action)
    assert np.array_equal(perturbed.state, clean.state)


def test_an_early_close_needs_the_recovering_expert_and_a_probability():
    scripted = make_env("battery_sorting", views=()).unwrapped
    with pytest.raises(InvalidValueError, match="recovering"):
        EarlyClose(scripted, 0.5, np.random.default_rng(0))
    recovering = make_env("battery_sorting", views=(), expert="recovering").unwrapped
    with pytest.raises(InvalidValueError, match=r"1\.5.*\[0, 1\]"):
        EarlyClose(recovering, 1.5, np.random.default_rng(0))
