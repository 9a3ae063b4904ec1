"""Delta actions: joint targets relative to the state and back, the gripper left absolute."""

import numpy as np
import pytest
import torch

from selvla.core.delta_actions import from_delta, to_delta
from selvla.core.errors import InvalidValueError


def test_joints_become_relative_to_the_state_and_the_gripper_stays_absolute():
    state = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.9], np.float32)
    actions = np.tile(np.arange(7, dtype=np.float32), (3, 1))  # [H=3, 7]
    before = state.copy()
    delta = to_delta(actions, state)
    assert np.allclose(delta[:, :6], actions[:, :6] - state[:6])
    assert np.array_equal(delta[:, 6], actions[:, 6])
    assert np.allclose(from_delta(delta, state), actions)
    assert np.array_equal(state, before)  # the input is not written


def test_batched_tensors_round_trip():
    generator = torch.Generator().manual_seed(0)
    actions = torch.randn(4, 5, 7, generator=generator)
    state = torch.randn(4, 7, generator=generator)
    delta = to_delta(actions, state)
    assert torch.allclose(delta[1, :, 2], actions[1, :, 2] - state[1, 2])
    assert torch.equal(delta[..., 6], actions[..., 6])
    assert torch.allclose(from_delta(delta, state), actions)


def test_mismatched_dimensions_are_named():
    with pytest.raises(InvalidValueError, match=r"\[5, 7\] and \[6\]"):
        to_delta(np.zeros((5, 7)), np.zeros(6))
    with pytest.raises(InvalidValueError, match="A > 6"):
        to_delta(np.zeros((5, 6)), np.zeros(6))
