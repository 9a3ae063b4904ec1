"""pi0's embedding of the flow-matching time: sines and cosines over log-spaced periods.

emb(t) = [sin(2π t / p_0) … sin(2π t / p_{F-1}) ; cos(2π t / p_0) … cos(2π t / p_{F-1})], with
F = width / 2 periods p_i = min_period · (max_period / min_period)^(i / (F - 1)). Computed in
float64, as LeRobot and openpi do: at t ≈ 1 the shortest period's angle is ~1600 rad, where
float32 would already lose ~1e-4 of the sine. Shared by SelVLA's own action expert and the pi0
model of `selvla.model.pi0`. Knows nothing of networks.
"""

import math

import torch

TIME_PERIODS = (4e-3, 4.0)
"""pi0's (min_period, max_period)."""


def time_embedding(
    t: torch.Tensor, width: int, min_period: float, max_period: float
) -> torch.Tensor:
    """t: [B] → [B, width] in t's dtype; `width` must be even."""
    # MPS has no float64; the only device where the angles are computed in float32.
    precise = torch.float32 if t.device.type == "mps" else torch.float64
    fraction = torch.linspace(0.0, 1.0, width // 2, dtype=precise, device=t.device)
    period = min_period * (max_period / min_period) ** fraction
    angle = t.to(precise)[:, None] * (2 * math.pi / period)[None]
    return torch.cat([torch.sin(angle), torch.cos(angle)], dim=-1).to(t.dtype)
