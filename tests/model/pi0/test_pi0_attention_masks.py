"""pi0's mask and positions, written out by hand for a short sequence."""

import pytest
import torch

from selvla.model.pi0.attention_masks import (
    MASKED,
    additive_mask,
    pi0_attention,
    token_positions,
)


def test_the_mask_is_prefix_bidirectional_state_then_actions():
    # prefix: two image tokens, one prompt token, one padded prompt token; suffix: state + 2 actions
    valid = torch.tensor([[True, True, True, False]])
    mask, _ = pi0_attention(valid, horizon=2)
    # rows are queries, columns keys:  i0 i1 p0 pad  s  a0 a1
    expected = torch.tensor(
        [
            [1, 1, 1, 0, 0, 0, 0],  # image 0: the whole prefix, never the suffix
            [1, 1, 1, 0, 0, 0, 0],  # image 1
            [1, 1, 1, 0, 0, 0, 0],  # prompt token: bidirectional with the images
            [0, 0, 0, 0, 0, 0, 0],  # padding sees nothing
            [1, 1, 1, 0, 1, 0, 0],  # state: the prefix and itself
            [1, 1, 1, 0, 1, 1, 1],  # action 0: prefix, state, every action
            [1, 1, 1, 0, 1, 1, 1],  # action 1
        ],
        dtype=torch.bool,
    )
    assert torch.equal(mask[0], expected)


def test_padding_takes_no_position():
    valid = torch.tensor([[True, True, False, False, True]])
    assert token_positions(valid).tolist() == [[0, 1, 1, 1, 2]]
    _, positions = pi0_attention(valid[:, :4], horizon=2)
    # the suffix starts right after the two valid prefix tokens, as if the padding were not there
    assert positions[0, 4:].tolist() == [2, 3, 4]


def test_the_additive_mask_is_zero_or_openpis_fill():
    mask = torch.tensor([[[True, False]]])
    additive = additive_mask(mask, torch.float32)
    assert additive.shape == (1, 1, 1, 2)
    assert additive.flatten().tolist() == [0.0, pytest.approx(MASKED)]
