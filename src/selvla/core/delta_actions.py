"""Joint targets relative to the current joint angles (openpi's delta actions), and back.

An action is 6 absolute joint targets + a gripper command. Across a whole chunk the targets
lead the state by a few hundredths of the action range per step, less than a learner's error in
those units: a policy that generates absolute targets drifts towards "stay where you are". A
delta policy generates `target - state` for the joints, normalised by the spread of those
differences, so the motion is the signal; the gripper command stays absolute (it is a command,
not a position). Both sides of the policy (training targets, sampled chunks) go through here.
"""

from typing import TypeVar

import numpy as np
import torch

from selvla.core.errors import InvalidValueError

Array = TypeVar("Array", torch.Tensor, np.ndarray)

DELTA_ACTION = "action.delta"
"""Normaliser feature of the relative action chunks [H, 7] (derived, never stored in datasets):
its statistics are computed over every chunk of the training data, as openpi computes them
after its DeltaActions transform."""

RELATIVE_DIMS = 6
"""The first 6 action dimensions (the joints) are made relative; the 7th, the gripper, is not."""


def _joints(actions: Array, state: Array) -> Array:
    """state [..., A] as a [..., 1, A] offset with zero on the gripper."""
    if actions.shape[-1] <= RELATIVE_DIMS or state.shape[-1] != actions.shape[-1]:
        raise InvalidValueError(
            f"delta actions need actions [..., H, A] and state [..., A] with the same A > "
            f"{RELATIVE_DIMS}; got {list(actions.shape)} and {list(state.shape)}"
        )
    offset = state[..., None, :] * 1  # a copy, of the state's own kind
    offset[..., RELATIVE_DIMS:] = 0
    return offset


def to_delta(actions: Array, state: Array) -> Array:
    """actions [..., H, A] absolute, state [..., A] → the same chunk with its joint targets
    relative to `state`'s joints (tensors or arrays, both of one kind)."""
    return actions - _joints(actions, state)


def from_delta(actions: Array, state: Array) -> Array:
    """The inverse of `to_delta`: relative joint targets [..., H, A] back to absolute ones."""
    return actions + _joints(actions, state)
