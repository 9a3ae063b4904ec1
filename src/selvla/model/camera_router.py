"""CameraRouter (paper III-B): per-sample importance weights of the K-1 routed views.

x = [AttnPool(prompt tokens) ; MeanPool(anchor tokens)] → MLP → softmax (paper) or per-view
sigmoid (multi-label, so that [1, 0, 1] is expressible). The ablations swap the inputs: anchor
tokens + robot state, or external-view tokens + prompt. Unavailable views get weight exactly 0
and the softmax is renormalised over the available ones. Knows nothing of fusion or actions.
"""

import torch
from torch import nn

from selvla.model.config import PolicyConfig

POOL_HEADS = 2
"""Learned queries of the prompt pooling: one can find the task, another the sensor words."""


class AttentionPool(nn.Module):
    """Attention pooling of a token sequence with `heads` learned queries.

    With a learned query q, a token's score q·W_k x is a learned linear function of x, so query
    and key projection fold into one Linear(D → heads); the value projection folds into the
    router MLP's first Linear (a weighted sum commutes with it). What is left is the same
    function as attention pooling with learned queries, in a handful of small ops: the router
    must stay a small share of the chunk.
    """

    def __init__(self, width: int, heads: int = POOL_HEADS) -> None:
        super().__init__()
        self.scores = nn.Linear(width, heads)
        self.scale = width**-0.5
        self.out_width = heads * width

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """tokens: [B, L, D], mask: [B, L] bool (True = valid, at least one per row).

        Returns [B, heads * D], one attention-weighted mean of the tokens per query.
        """
        scores = (self.scores(tokens) * self.scale).masked_fill(~mask[..., None], float("-inf"))
        attention = scores.softmax(dim=1)  # [B, L, heads]
        return (attention.transpose(1, 2) @ tokens).flatten(1)


class CameraRouter(nn.Module):
    """Importance weights W ∈ R^(K-1) of the routed views."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        dims = config.dims
        self.inputs = config.router
        self.activation = config.router_activation
        self.temperature = config.router_temperature
        self.reads_view = "external" if self.inputs == "external_prompt" else config.anchor_view
        """The view whose tokens are mean-pooled."""
        if self.inputs == "wrist_state":
            self.state_proj = nn.Linear(config.state_dim, dims.width)
            context = dims.width
        else:
            self.prompt_pool = AttentionPool(dims.width)
            context = self.prompt_pool.out_width
        self.mlp = nn.Sequential(
            nn.LayerNorm(context + dims.width),
            nn.Linear(context + dims.width, dims.router_hidden),
            nn.GELU(),
            nn.Linear(dims.router_hidden, len(config.routed_views)),
        )

    def forward(
        self,
        view_tokens: torch.Tensor,
        prompt_tokens: torch.Tensor,
        prompt_mask: torch.Tensor,
        state: torch.Tensor,
        available: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Route one batch.

        view_tokens: [B, N, D] tokens of `reads_view`; prompt_tokens: [B, L, D];
        prompt_mask: [B, L] bool; state: [B, state_dim] normalised;
        available: [B, K-1] bool per routed view.
        Returns (weights [B, K-1] in [0, 1], logits [B, K-1] before the activation).
        """
        visual = view_tokens.mean(dim=1)
        if self.inputs == "wrist_state":
            context = self.state_proj(state)
        else:
            context = self.prompt_pool(prompt_tokens, prompt_mask)
        logits = self.mlp(torch.cat([context, visual], dim=-1))
        if self.temperature != 1.0:
            logits = logits / self.temperature
        if self.activation == "sigmoid":
            weights = torch.sigmoid(logits)
        else:
            # Renormalise over available views. A large finite fill, not -inf: a row with no
            # view available then gets uniform weights (no NaN), zeroed just below.
            weights = torch.softmax(logits.masked_fill(~available, -1e9), dim=-1)
        return weights * available, logits
