"""Sub-tasks are scored as an evaluator on the real cell would: an event is latched when it
happens (the button held for 1.3 s), an outcome is read at the end (a battery on the belt)."""

import mujoco
import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.sim import TASK_NAMES, get_task_spec
from selvla.sim.env import WorkCellEnv
from selvla.sim.tasks.base import TaskSpec, set_free_pose
from selvla.sim.tasks.valve_operation import HOLD_STEPS


def test_every_subtask_is_an_event_or_an_outcome():
    kinds = {name: get_task_spec(name) for name in TASK_NAMES}
    valve = kinds["valve_operation"]
    assert valve.subtask_kind("button_held") == "event"
    assert valve.subtask_kind("hot_valve_open") == "event"
    assert valve.subtask_kind("other_valve_closed") == "outcome"
    for name in ("battery_sorting", "wire_selection"):
        assert {kinds[name].subtask_kind(s) for s in kinds[name].subtasks} == {"outcome"}


def test_an_event_must_name_a_subtask():
    spec = get_task_spec("valve_operation")
    fields = {k: getattr(spec, k) for k in spec.__dataclass_fields__}
    with pytest.raises(InvalidValueError, match="button_held"):
        TaskSpec(**{**fields, "events": ("button_hold",)})


def test_an_event_that_stopped_holding_still_counts():
    env = WorkCellEnv("valve_operation", views=())
    env.reset(seed=100001)
    # Skip the valve: the expert visits the lever, then presses, so the episode cannot end.
    env.expert.stages = [
        s for s in env.expert.stages if s.phase not in ("grasping", "rotating", "releasing")
    ]
    info: dict = {}
    for _ in range(env.max_steps):
        _, _, _, _, info = env.step(env.expert_action())
        if info["subtask_success"]["button_held"]:
            break
    assert env.task.held_steps == HOLD_STEPS
    # Lift off the button: the press stops holding, the latched event stays.
    lift = env.expert_action()
    lift[:6] = env.data.qpos[env._arm_qpos] + np.array([0.0, -0.15, -0.1, 0.0, 0.0, 0.0])
    for _ in range(10):
        _, _, terminated, _, info = env.step(lift)
    assert env.task.held_steps == 0
    assert not env.task.subtask_success(env.model, env.data)["button_held"]
    assert info["subtask_success"]["button_held"] and not terminated


def test_an_outcome_undone_before_the_end_does_not_count():
    env = WorkCellEnv("battery_sorting", views=())
    # hidden 0: the left battery, picked first, is the normal one, bound for the conveyor.
    env.reset(seed=3, options={"hidden_value": 0})
    task = env.task
    info: dict = {}
    for _ in range(env.max_steps):
        _, _, _, _, info = env.step(env.expert_action())
        if info["subtask_success"]["normal_battery_on_conveyor"]:
            break
    assert info["subtask_success"]["normal_battery_on_conveyor"]
    # Knock it off the belt onto the table.
    set_free_pose(env.model, env.data, task.normal, np.array([0.3, -0.12, 0.013]), 0.0)
    _, _, _, _, info = env.step(env.expert_action())
    assert not info["subtask_success"]["normal_battery_on_conveyor"]


def test_scores_restart_with_the_episode():
    env = WorkCellEnv("valve_operation", views=())
    env.reset(seed=0)
    env.task._happened.add("button_held")
    _, info = env.reset(seed=0)
    assert not any(info["subtask_success"].values())


def test_the_valve_progress_measures_what_its_sub_tasks_check():
    from selvla.core.constants import FPS, INFO_PROGRESS
    from selvla.sim import make_env
    from selvla.sim.tasks.valve_operation import (
        HOLD_STEPS,
        OPEN_ENOUGH,
        PRESSED_DEPTH,
        TURNED_IN_GRIP,
    )

    env = make_env("valve_operation", views=()).unwrapped
    _, info = env.reset(seed=4)
    start = info[INFO_PROGRESS]
    assert sorted(start) == sorted(
        ["hot_valve_rad", "turned_in_grip_rad", "button_depth_mm", "button_pressed_s"]
    )
    assert start["hot_valve_rad"] == start["turned_in_grip_rad"] == start["button_pressed_s"] == 0
    assert abs(start["button_depth_mm"]) < 1  # at rest
    peak = dict(info[INFO_PROGRESS])
    while True:
        _, _, terminated, truncated, info = env.step(env.expert_action())
        peak = {k: max(v, info[INFO_PROGRESS][k]) for k, v in peak.items()}
        if terminated or truncated:
            break
    assert all(info["subtask_success"].values())
    assert peak["hot_valve_rad"] >= OPEN_ENOUGH and peak["turned_in_grip_rad"] >= TURNED_IN_GRIP
    assert peak["button_depth_mm"] >= 1000 * PRESSED_DEPTH
    assert peak["button_pressed_s"] >= HOLD_STEPS / FPS
    assert make_env("battery_sorting", views=()).unwrapped.reset(seed=0)[1][INFO_PROGRESS] == {}


def test_places_tell_the_other_bin_from_held_and_elsewhere():
    from selvla.core.constants import INFO_PLACES
    from selvla.sim.tasks.wire_selection import BIN_WALL, FRONT_BIN, REAR_BIN

    env = WorkCellEnv("wire_selection", views=())
    _, info = env.reset(seed=0, options={"hidden_value": 0})
    assert info[INFO_PLACES] == {
        "left_wire_in_its_bin": "elsewhere",
        "right_wire_in_its_bin": "elsewhere",
    }  # on the rack
    task = env.task
    thick, thin = task.thick, next(w for w in ("wire_left", "wire_right") if w != task.thick)
    set_free_pose(env.model, env.data, thick, np.array([*REAR_BIN, BIN_WALL / 2]), 0.0)
    set_free_pose(env.model, env.data, thin, np.array([*REAR_BIN, BIN_WALL / 2]), 0.0)
    mujoco.mj_forward(env.model, env.data)
    places = task.places(env.model, env.data)
    by_wire = dict(zip(("wire_left", "wire_right"), places.values(), strict=True))
    assert by_wire == {thick: "other_target", thin: "target"}  # the thin wire's bin is the rear
    set_free_pose(env.model, env.data, thick, np.array([*FRONT_BIN, BIN_WALL / 2]), 0.0)
    mujoco.mj_forward(env.model, env.data)
    assert "other_target" not in task.places(env.model, env.data).values()


def test_the_expert_leaves_every_battery_in_its_place_and_holds_while_carrying():
    from selvla.core.constants import INFO_PLACES

    env = WorkCellEnv("battery_sorting", views=())
    _, info = env.reset(seed=3)
    seen: set[str] = set()
    for _ in range(env.max_steps):
        _, _, terminated, truncated, info = env.step(env.expert_action())
        seen |= set(info[INFO_PLACES].values())
        if terminated or truncated:
            break
    assert all(info["subtask_success"].values())
    assert set(info[INFO_PLACES].values()) == {"target"}
    assert "held" in seen
