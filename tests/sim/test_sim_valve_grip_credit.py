"""The turn of a valve lever is credited to the grip (`GRIP_HOLD_STEPS`): a one-step flicker of
the contact mid-turn (a shaky arm on a force-limited grip) keeps the credit, a longer loss of
every contact does not, a single finger never starts a grip, and random actions that knock the
lever about still earn nothing."""

import numpy as np
import pytest

from selvla.sim.env import WorkCellEnv
from selvla.sim.tasks.valve_operation import TURNED_IN_GRIP

SEED = 0
RANDOM_SEEDS = range(100000, 100060)
"""Uniform-random rollouts (rng seeded with the env seed); 12 of them knock a lever past
OPEN_ENOUGH, one (100032) turns it 1.8 rad against a single finger."""


def _expert_turn(lost_for: int, fingers=(False, False)) -> tuple[float, list[float]]:
    """The hot lever's credit after the expert's episode, with the fingers on the hot lever
    reported as `fingers` (left, right) for `lost_for` consecutive steps from the middle of the
    turn (-1: the whole episode); and the lever's angle after every step."""
    env = WorkCellEnv("valve_operation", views=())
    env.reset(seed=SEED)
    task, expert = env.task, env.expert
    fingers_on, lost = task._fingers_on, {"steps": 0 if lost_for >= 0 else env.max_steps}

    def flickering(data, name):
        return fingers if name == task.hot and lost["steps"] > 0 else fingers_on(data, name)

    task._fingers_on = flickering
    angles: list[float] = []
    for _ in range(env.max_steps):
        if expert.phase == "rotating" and expert.k == expert.duration // 2 and lost_for > 0:
            lost["steps"], lost_for = lost_for, 0
        _, _, terminated, truncated, _ = env.step(env.expert_action())
        lost["steps"] = max(lost["steps"] - 1, 0)
        angles.append(float(env.data.qpos[task._hinge[task.hot]]))
        if terminated or truncated:
            break
    return task.turned_in_grip[task.hot], angles


def test_a_one_step_contact_flicker_mid_turn_still_credits_the_turn():
    clean, angles = _expert_turn(lost_for=0)
    flicker, same_angles = _expert_turn(lost_for=1)
    assert angles == same_angles  # the flicker is in the bookkeeping only, not the physics
    assert clean >= TURNED_IN_GRIP
    assert flicker == pytest.approx(clean, abs=1e-12)


def test_one_finger_off_for_a_few_steps_keeps_the_grip():
    clean, _ = _expert_turn(lost_for=0)
    assert _expert_turn(lost_for=4, fingers=(True, False))[0] == pytest.approx(clean, abs=1e-12)


def test_a_single_finger_never_starts_a_grip():
    assert _expert_turn(lost_for=-1, fingers=(True, False))[0] == 0.0


def test_every_contact_lost_for_two_steps_loses_the_step_in_between():
    clean, angles = _expert_turn(lost_for=0)
    lost, _ = _expert_turn(lost_for=2)
    turn = np.diff(angles)
    # Exactly one step's rotation is forfeited, and it was a real part of the turn.
    forfeited = clean - lost
    assert forfeited > 0.02
    assert np.min(np.abs(turn - forfeited)) < 1e-9


def test_random_actions_earn_no_turn_in_the_grip():
    env = WorkCellEnv("valve_operation", views=())
    low, high = env.action_space.low, env.action_space.high
    for seed in RANDOM_SEEDS:
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        info: dict = {}
        for _ in range(env.max_steps):
            _, _, terminated, truncated, info = env.step(rng.uniform(low, high))
            if terminated or truncated:
                break
        credit = env.task.turned_in_grip
        assert max(credit.values()) < 0.5 * TURNED_IN_GRIP, f"seed {seed}: {credit}"
        assert not any(info["subtask_success"].values()), f"seed {seed}: {info}"
