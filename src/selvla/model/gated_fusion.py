"""Dynamic gating and channel fusion (paper III-B).

F'_v = γ_v ⊙ (w_v · F_v) for every routed view v, γ_v ∈ R^D initialised to 1; the anchor tokens
and the gated views are concatenated along channels and projected back with Linear(K·D → D), so
the backbone sees one view's worth of tokens. A view with weight 0 contributes exactly zero,
which is what lets the policy skip encoding it. Knows nothing of where the weights come from.
"""

import torch
from torch import nn


class GatedChannelFusion(nn.Module):
    """K views of N tokens → one fused set of N tokens."""

    def __init__(self, num_routed: int, width: int) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(num_routed, width))
        self.project = nn.Linear((num_routed + 1) * width, width)

    def forward(
        self, anchor: torch.Tensor, routed: torch.Tensor, weights: torch.Tensor
    ) -> torch.Tensor:
        """anchor: [B, N, D]; routed: [B, K-1, N, D]; weights: [B, K-1] → fused [B, N, D]."""
        # γ ⊙ (w · F) = (w γ) ⊙ F: scale the small [B, K-1, 1, D] factor, then the tokens once.
        gated = (weights[:, :, None, None] * self.gamma[None, :, None, :]) * routed
        channels = torch.cat([anchor[:, :, None], gated.transpose(1, 2)], dim=2)  # [B, N, K, D]
        return self.project(channels.flatten(2))
