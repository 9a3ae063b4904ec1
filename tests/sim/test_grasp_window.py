"""The grasp window moves only the expert's grasps, by exactly the offset asked, in the frame
that `GraspGoals.offset` measures a policy's grasps in."""

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.sim.env import WorkCellEnv
from selvla.sim.grasp_offset import GraspGoals, grasp_moves
from selvla.sim.grasp_window import axis_offset, displaced_grasps, window_episode
from selvla.sim.tasks.base import Stage


def test_a_displaced_grasp_is_measured_at_its_offset():
    env = WorkCellEnv("battery_sorting", views=())
    env.reset(seed=3)
    plan = env.expert.stages
    offset = np.array([0.012, -0.007, 0.004])
    moved = displaced_grasps(plan, offset)
    goals = GraspGoals(plan)
    for i in grasp_moves(plan):
        position, yaw = moved[i].goal(env.model, env.data)
        env.data.site("tcp").xpos[:] = position  # where the displaced expert would close
        original_yaw = plan[i].goal(env.model, env.data)[1]
        assert yaw == original_yaw
        measured = goals.offset(env.model, env.data)[:3] / 1000
        np.testing.assert_allclose(measured, offset, atol=1e-9)


def test_only_the_moves_onto_a_grasp_change():
    env = WorkCellEnv("wire_selection", views=())
    env.reset(seed=0)
    plan = env.expert.stages
    moved = displaced_grasps(plan, axis_offset("up", 10.0))
    moves = grasp_moves(plan)
    assert [plan[i].phase for i in moves] == ["adjusting", "adjusting"]
    assert [i for i, (a, b) in enumerate(zip(plan, moved, strict=True)) if a is not b] == moves
    for i in moves:
        before, after = plan[i].goal(env.model, env.data), moved[i].goal(env.model, env.data)
        assert after[0][2] - before[0][2] == pytest.approx(0.010)


def test_an_undisplaced_window_episode_is_the_experts_own():
    env = WorkCellEnv("wire_selection", views=())
    assert all(window_episode(env, 50000, np.zeros(3)).values())


def test_a_grasp_far_off_fails_and_bad_offsets_are_refused():
    env = WorkCellEnv("wire_selection", views=())
    assert not any(window_episode(env, 50000, axis_offset("up", 30.0)).values())
    with pytest.raises(InvalidValueError, match="expected 3 values"):
        window_episode(env, 50000, [0.0, 0.0])
    with pytest.raises(InvalidValueError, match="axis 'sideways'"):
        axis_offset("sideways", 1.0)
    with pytest.raises(InvalidValueError, match="scripted expert"):
        window_episode(WorkCellEnv("wire_selection", views=(), expert="recovering"), 0, np.zeros(3))
    first = Stage("adjusting", lambda m, d: ([0.4, 0.0, 0.1], 0.0), 0.0)
    with pytest.raises(InvalidValueError, match="starts with a move onto a grasp"):
        displaced_grasps([first, Stage("grasping", None, 1.0)], np.zeros(3))
