"""Dynamic gating and channel fusion (paper III-B).

F'_v = γ_v ⊙ (w_v · F_v) for every routed view v, γ_v ∈ R^D initialised to 1; the anchor tokens
and the gated views are concatenated along channels and projected back with Linear(K·D → D), so
the backbone sees one view's worth of tokens. A view with weight 0 contributes exactly zero,
which is what lets the policy skip encoding it. `pass_anchor_through` sets the projection so that
F_fused = F_anchor, for a backbone pretrained on the anchor view alone (pi0). Knows nothing of
where the weights come from.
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

    def pass_anchor_through(self) -> None:
        """Set the projection to F_fused = F_anchor: [I | 0 … 0] and no bias.

        A backbone pretrained on the anchor view alone then starts from its own prefix, whatever
        the routed views and weights (the γ stay at 1). The routed columns start at zero as a
        LoRA B matrix or a ControlNet zero convolution does: their gradient, the gated features
        times the backbone's, is not zero, so they grow from the first step, and with them the
        router's share of the action loss's gradient (at the very first step it gets only the
        routing loss's).
        """
        width = self.project.out_features
        weight = self.project.weight
        with torch.no_grad():
            weight.zero_()
            weight[:, :width].copy_(torch.eye(width, dtype=weight.dtype, device=weight.device))
            self.project.bias.zero_()
