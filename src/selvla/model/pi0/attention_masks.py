"""pi0's attention pattern: which token sees which, and where each token sits for RoPE.

The sequence is [images ; prompt | state | actions] and splits into blocks (big_vision's prefix-LM
rule, which LeRobot's and openpi's pi0 use): a token sees every valid token of its own block and
of the blocks before it. Images and prompt form block 0, so they attend bidirectionally and never
see the suffix; the state token opens block 1 (it sees the prefix and itself); the first action
token opens block 2 and the others join it (they see the prefix, the state and each other).
Padding (an absent camera's tokens, a padded prompt token) is seen by no token and takes no
position: positions = cumsum(valid) - 1, so a prompt padded to 48 tokens places the suffix exactly
where the unpadded prompt would. Knows nothing of the networks.
"""

import torch

MASKED = -2.3819763e38
"""Added to a masked score: openpi's value, finite so that a padding query (which sees nothing)
gets a uniform row instead of NaN, and large enough that exp() of a masked score is exactly 0."""


def block_attention(valid: torch.Tensor, block_starts: torch.Tensor) -> torch.Tensor:
    """Who sees whom under the block rule.

    valid: [B, T] bool (False = padding); block_starts: [T] int, 1 where a token opens a block.
    Returns [B, T, T] bool, [b, query, key] = True where the query sees the key.
    """
    block = torch.cumsum(block_starts, dim=0)
    sees = block[None, :] <= block[:, None]  # [query, key]
    return sees[None] & valid[:, None, :] & valid[:, :, None]


def token_positions(valid: torch.Tensor) -> torch.Tensor:
    """valid: [B, T] bool → RoPE positions [B, T] long; padding repeats its neighbour's."""
    return torch.cumsum(valid.long(), dim=1) - 1


def suffix_block_starts(horizon: int, device: torch.device) -> torch.Tensor:
    """[1 + H] long: the state token opens a block, the first action token the next one."""
    starts = torch.zeros(1 + horizon, dtype=torch.long, device=device)
    starts[:2] = 1
    return starts


def pi0_attention(prefix_valid: torch.Tensor, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The mask and positions of the whole sequence [prefix ; state ; H actions].

    prefix_valid: [B, P] bool. Returns (mask [B, T, T] bool, positions [B, T] long), T = P + 1 + H.
    The suffix is never padded. The cached Euler step uses the last 1 + H rows of both.
    """
    batch, length = prefix_valid.shape
    device = prefix_valid.device
    ones = torch.ones(batch, 1 + horizon, dtype=torch.bool, device=device)
    valid = torch.cat([prefix_valid, ones], dim=1)
    starts = torch.cat(
        [torch.zeros(length, dtype=torch.long, device=device), suffix_block_starts(horizon, device)]
    )
    return block_attention(valid, starts), token_positions(valid)


def additive_mask(mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """mask: [B, Tq, Tk] bool → [B, 1, Tq, Tk] of 0 (seen) or `MASKED`, added to the scores."""
    return torch.where(mask[:, None], 0.0, MASKED).to(dtype)
