"""The recovering expert: the scripted expert on its own rollouts, and a recovery from a state
the scripted expert cannot get out of."""

import numpy as np
import pytest

from selvla.sim import make_env, robot
from selvla.sim.ik import ArmIK
from selvla.sim.recovering_expert import CONFIRM_STEPS
from selvla.sim.tasks.base import SEGMENT, Carried, resume_pick_and_place, set_free_pose
from selvla.sim.tasks.battery_sorting import BATTERIES, HALF
from selvla.sim.tasks.valve_operation import ValveOperation


def _expert_rollout(env, seed):
    env.reset(seed=seed)
    actions = []
    while True:
        actions.append(env.expert_action())
        _, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated:
            return np.stack(actions), info


@pytest.mark.parametrize(("seed", "settle"), [(3, 0), (11, 0), (3, 5)])
@pytest.mark.parametrize("task", ["battery_sorting", "wire_selection", "valve_operation"])
def test_on_its_own_rollouts_it_acts_exactly_as_the_scripted_expert(task, seed, settle):
    scripted = make_env(task, views=(), grasp_settle=settle).unwrapped
    recovering = make_env(task, views=(), expert="recovering", grasp_settle=settle).unwrapped
    ours, info = _expert_rollout(recovering, seed)
    theirs, _ = _expert_rollout(scripted, seed)
    assert np.array_equal(ours, theirs)
    assert all(info["subtask_success"].values())


def _drop_after_lifting(env, seed):
    """Run the env's expert until the first battery is lifted, put the battery back on the table
    10 cm away, and let the expert go on; returns the final info and the stages visited after."""
    env.reset(seed=seed)
    stages_after = []
    dropped = False
    while True:
        action = env.expert_action()
        _, _, terminated, truncated, info = env.step(action)
        if dropped:
            stages_after.append(env.expert.index)
        elif env.expert.stage.phase == "transporting":
            first = BATTERIES[0]
            position = env.data.body(first).xpos.copy()
            set_free_pose(env.model, env.data, first, np.array([0.42, 0.02, HALF[2]]), 0.0)
            assert position[2] > 0.05  # it was carried
            dropped = True
        if terminated or truncated:
            return info, stages_after


def test_a_dropped_battery_is_picked_up_again_where_it_fell():
    recovering = make_env("battery_sorting", views=(), expert="recovering").unwrapped
    info, stages = _drop_after_lifting(recovering, 5)
    assert 0 in stages  # back to approaching the first battery
    assert all(info["subtask_success"].values())
    # The scripted expert goes on transporting nothing and leaves the first battery behind.
    scripted = make_env("battery_sorting", views=(), expert="scripted").unwrapped
    info, stages = _drop_after_lifting(scripted, 5)
    assert 0 not in stages
    assert not all(info["subtask_success"].values())


def _objects(**first):
    base = {"placed": False, "held": False, "lifted": False, "over_destination": False}
    return [Carried(**{**base, **first}), Carried(**base)]


@pytest.mark.parametrize(
    ("index", "first", "strayed", "expected"),
    [
        (0, {}, False, 0),  # nothing contradicts the plan
        (4, {"held": True, "lifted": True}, False, 4),
        (4, {}, False, 0),  # transporting nothing: approach it again
        (5, {"lifted": True}, True, 0),
        (1, {"held": True}, False, 3),  # the policy grasped early: lift
        (3, {"held": True, "lifted": True}, False, 3),  # the expert's own lift goes on
        (3, {"held": True, "lifted": True}, True, 4),  # the policy lifted it: transport
        (4, {"held": True, "over_destination": True}, True, 5),  # and carried it: place
        (2, {"placed": True}, False, SEGMENT),  # already placed: the next object
        (6, {"placed": True}, False, 6),  # releasing what is placed goes on
    ],
)
def test_pick_and_place_resumes_where_the_world_is(index, first, strayed, expected):
    assert resume_pick_and_place(index, _objects(**first), strayed) == expected


def test_a_valve_the_policy_opened_and_let_go_sends_the_expert_on_to_the_button():
    env = make_env("valve_operation", views=(), expert="recovering").unwrapped
    env.reset(seed=3)
    while True:  # the expert grips the hot lever and turns it open
        _, _, _, _, info = env.step(env.expert_action())
        if env.expert.phase == "rotating" and info["subtask_success"]["hot_valve_open"]:
            break
    # Another actor lets go and pulls the arm back home, 20 cm and more from the lever.
    away = np.array([*robot.HOME_QPOS, 0.0], dtype=np.float32)
    phases = []
    for _ in range(12):
        env.step(away)
        phases.append(env.expert.phase)
    assert phases[-1] == "transporting"  # not turning a lever it no longer holds
    assert "lifting" not in phases  # nor going back to the lever first
    np.testing.assert_array_equal(env.expert_action()[6], 1.0)  # the pads close for the press


def test_a_grasp_the_policy_begins_near_the_goal_is_labelled_closed():
    env = make_env("battery_sorting", views=(), expert="recovering").unwrapped
    env.reset(seed=3)
    while env.expert.phase != "adjusting":
        env.step(env.expert_action())
    # Another actor stops 18 mm above the grasp pose (the expert's move ends within 8 mm) ...
    arm = env.data.qpos[env.expert._arm_qpos]
    hover = ArmIK().solve(
        arm, env.expert.goal_pos + np.array([0.0, 0.0, 0.018]), env.expert.goal_yaw
    )
    for _ in range(10):
        env.step(np.array([*hover, 0.0], dtype=np.float32))
    assert env.expert.phase == "adjusting"
    # ... and closes the gripper there.
    for _ in range(CONFIRM_STEPS + 1):
        env.step(np.array([*hover, 1.0], dtype=np.float32))
    assert env.expert.phase == "grasping"
    assert env.expert_action()[6] == 1.0  # the label closes with it, not "open and go on"


def test_the_valve_stage_indices_name_its_plan():
    phases = [stage.phase for stage in ValveOperation().plan()]
    assert phases[1:5] == ["adjusting", "grasping", "rotating", "releasing"]


def test_an_unknown_expert_names_the_valid_ones():
    with pytest.raises(ValueError, match="recovering"):
        make_env("battery_sorting", views=(), expert="recovring")
