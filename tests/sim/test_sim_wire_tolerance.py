"""The wire cell forgives a shaky arm as a real one would: an insulated copper wire, heavy
enough that the force-limited pads hold it, slides on the rack's smooth rails into a jaw that
closes off-centre; a grasp a few centimetres along the wire keeps its pads off the rails; and
random actions still sort no wire."""

import numpy as np
import pytest

from selvla.sim.env import WorkCellEnv
from selvla.sim.grasp_window import axis_offset, window_episode
from selvla.sim.tasks.wire_selection import (
    HALF_LENGTH,
    INSULATION_FRICTION,
    RAIL_FRICTION,
    RAIL_GAP,
    RAIL_HALF_WIDTH,
    WIRE_OFFSET,
    WIRES,
)
from selvla.sim.tolerance import Perturbation, perturbed_episode

SCALE = np.array([0.54, 0.26, 0.33, 0.01, 0.26, 0.61])
"""About the wire expert's normalised action unit per joint (rad), fixed so that the tests
need no demonstrations."""

FORMERLY_FAILED = (50004, 50008)
"""Seeds of iid noise σ 0.05 (~16 mm RMS at the tool) on which a light wire sticking to the
rails was missed by the closing jaw or squeezed out of it (density 1500, friction 1.4 on rails
of 1.2: 50004 lost one wire, 50008 both)."""


@pytest.mark.parametrize("seed", FORMERLY_FAILED)
def test_the_expert_sorts_both_wires_under_two_centimetres_of_noise(seed):
    env = WorkCellEnv("wire_selection", views=())
    outcome, _, _ = perturbed_episode(env, seed, Perturbation("iid_0.05", 0.05), SCALE)
    assert all(outcome.values()), outcome


def test_the_wire_slides_on_the_rails_and_the_pads_grip_it():
    env = WorkCellEnv("wire_selection", views=())
    model = env.model
    rack = {g for g in range(model.ngeom) if model.geom_bodyid[g] == model.body("rack").id}
    capsule = env.task._capsule[WIRES[0]]
    pads = [model.geom(name).id for name in ("pad_left", "pad_right")]
    # MuJoCo uses the larger coefficient of a pair.
    assert max(model.geom_friction[capsule, 0], *model.geom_friction[list(rack), 0]) == max(
        INSULATION_FRICTION, RAIL_FRICTION
    )
    assert min(model.geom_friction[pads, 0]) >= 3 * INSULATION_FRICTION


def test_the_pads_clear_the_rails_a_few_centimetres_along_the_wire_and_the_wire_spans_them():
    model = WorkCellEnv("wire_selection", views=()).model
    pad_half_width = model.geom("pad_left").size[0]
    rail_inner_edge = RAIL_GAP - RAIL_HALF_WIDTH
    assert rail_inner_edge - WIRE_OFFSET - pad_half_width >= 0.028
    # Wherever the wire lies, each end rests on a rail for at least 1 cm.
    assert HALF_LENGTH - WIRE_OFFSET - rail_inner_edge >= 0.01


@pytest.mark.parametrize("seed", (50000, 50001))
@pytest.mark.parametrize("across_m", (-0.02, 0.02))
def test_a_grasp_two_centimetres_along_the_wire_still_sorts_it(seed, across_m):
    """With rails at ±4 cm, a pad landed on a rail in each of these four episodes, and the
    closing jaw missed a wire. (Along the wire is across the fingers' closing axis.)"""
    env = WorkCellEnv("wire_selection", views=())
    outcome = window_episode(env, seed, axis_offset("across", across_m * 1000))
    assert all(outcome.values()), outcome


def test_random_actions_sort_no_wire():
    env = WorkCellEnv("wire_selection", views=())
    low, high = env.action_space.low, env.action_space.high
    for seed in range(100000, 100020):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(env.max_steps):
            _, _, terminated, truncated, info = env.step(rng.uniform(low, high))
            assert not any(info["subtask_success"].values()), f"seed {seed}: {info}"
            if terminated or truncated:
                break
