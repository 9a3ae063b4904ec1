"""Flow matching as pi0: the noise path, the training target and the Euler sampler.

Convention (pi0): t = 1 is pure noise, t = 0 the data. x_t = t·ε + (1 − t)·a, the velocity target
is u = ε − a, and sampling integrates dx/dt = v from t = 1 to 0. Knows nothing of networks.
"""

from collections.abc import Callable

import torch


def sample_time(batch: int, beta: tuple[float, float], device: torch.device) -> torch.Tensor:
    """[B] times from Beta(a, b) mapped into [0.001, 1] (pi0 keeps t away from 0).

    Beta(1.5, 1) leans towards t = 1, the noisy end, where the velocity is hardest to predict.
    Draws from the global torch RNG, which the training loop seeds.
    """
    t = torch.distributions.Beta(*beta).sample((batch,))
    return (t * 0.999 + 0.001).to(device)


def interpolate(
    actions: torch.Tensor, noise: torch.Tensor, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """actions, noise: [B, H, A]; t: [B] → (x_t [B, H, A], target velocity u [B, H, A])."""
    tt = t[:, None, None]
    return tt * noise + (1 - tt) * actions, noise - actions


def euler_sample(
    velocity: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], noise: torch.Tensor, steps: int
) -> torch.Tensor:
    """Integrate x from t = 1 (x = noise [B, H, A]) to t = 0 in `steps` Euler steps → [B, H, A]."""
    dt = -1.0 / steps
    x = noise
    for i in range(steps):
        t = torch.full((noise.shape[0],), 1.0 + i * dt, device=noise.device, dtype=noise.dtype)
        x = x + dt * velocity(x, t)
    return x
