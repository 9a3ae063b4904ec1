"""The tolerance sweep is deterministic for a seed, perturbs only what it says, and measures the
displacement it commands."""

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.sim.env import WorkCellEnv
from selvla.sim.tolerance import (
    Perturbation,
    action_scale,
    run_cell,
    sweep_seeds,
)

SCALE = np.array([0.2, 0.27, 0.44, 2e-5, 0.39, 1.1])
"""About the valve expert's scale; fixed so that the tests need no demonstrations."""


def test_a_tiny_cell_run_twice_gives_the_same_result():
    env = WorkCellEnv("valve_operation", views=(), max_steps=40)
    cell = Perturbation("iid", 0.05)
    first = run_cell(env, cell, [50000, 50001], SCALE)
    second = run_cell(env, cell, [50000, 50001], SCALE)
    assert first.outcomes == second.outcomes
    assert first.squared_displacement_m2 == second.squared_displacement_m2
    assert first.steps == second.steps == 80
    assert first.rms_tool_mm > 1.0


def test_held_noise_is_redrawn_only_at_chunk_boundaries(monkeypatch):
    env = WorkCellEnv("battery_sorting", views=(), max_steps=8)
    clean, executed = [], []
    expert_action, step = env.expert_action, env.step

    def recording_expert_action():
        clean.append(expert_action())
        return clean[-1]

    def recording_step(action):
        executed.append(np.asarray(action))
        return step(action)

    monkeypatch.setattr(env, "expert_action", recording_expert_action)
    monkeypatch.setattr(env, "step", recording_step)
    run_cell(env, Perturbation("held", 0.05, chunk=4), [50000], SCALE)
    offsets = np.array(executed) - np.array(clean)
    np.testing.assert_allclose(offsets[1:4, :6], offsets[[0, 0, 0], :6], atol=1e-5)
    assert np.abs(offsets[4, :6] - offsets[0, :6]).max() > 1e-4
    np.testing.assert_array_equal(offsets[:, 6], 0.0)  # the gripper command is the expert's


def test_the_expert_cell_commands_no_displacement():
    env = WorkCellEnv("wire_selection", views=(), max_steps=10)
    cell = run_cell(env, Perturbation("expert", 0.0), [50000], SCALE)
    assert cell.rms_tool_mm == 0.0 and cell.steps == 10


def test_the_scale_is_one_quantile_unit_of_the_demonstrations():
    env = WorkCellEnv("battery_sorting", views=())
    scale = action_scale(env, seeds=[0], floor=0.01)
    assert scale.shape == (6,) and scale[0] > 0.05
    assert scale[3] == 0.01  # the forearm roll barely moves: the floor binds


def test_bad_cells_are_refused():
    with pytest.raises(InvalidValueError, match="chunk"):
        Perturbation("x", 0.1, chunk=0)
    with pytest.raises(InvalidValueError, match="sigma"):
        Perturbation("x", -0.1)
    with pytest.raises(InvalidValueError, match="at least one seed"):
        sweep_seeds(0)
