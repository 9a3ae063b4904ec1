"""Learning-rate schedule: linear warm-up then cosine decay to a floor. Knows nothing else."""

import math

import torch

from selvla.core.errors import InvalidValueError


def warmup_cosine(step: int, *, warmup_steps: int, total_steps: int, min_ratio: float) -> float:
    """Multiplier of the peak learning rate at optimizer step `step` (0-based).

    Rises linearly over `warmup_steps` (the first step already gets 1/warmup of the peak, so no
    step is wasted at lr = 0), then follows a half cosine from 1 to `min_ratio` at `total_steps`.
    """
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    decay_steps = max(1, total_steps - warmup_steps)
    progress = min(1.0, (step - warmup_steps) / decay_steps)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def make_scheduler(
    optimizer: torch.optim.Optimizer, *, warmup_steps: int, total_steps: int, min_ratio: float
) -> torch.optim.lr_scheduler.LambdaLR:
    """A `LambdaLR` whose state_dict resumes exactly (the lambda itself is rebuilt, not saved)."""
    if total_steps < 1:
        raise InvalidValueError(f"total_steps={total_steps}: expected >= 1")
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer,
        lambda step: warmup_cosine(
            step, warmup_steps=warmup_steps, total_steps=total_steps, min_ratio=min_ratio
        ),
    )
