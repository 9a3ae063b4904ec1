"""CameraRouter (paper III-B): per-sample importance weights of the K-1 routed views.

x = [AttnPool(prompt tokens) ; MeanPool(anchor tokens)] → MLP → softmax (paper) or per-view
sigmoid (multi-label, so that [1, 0, 1] is expressible). The ablations swap the inputs: anchor
tokens + robot state, or external-view tokens + prompt. Unavailable views get weight exactly 0
and the softmax is renormalised over the available ones. Built from a `RouterConfig`, which a
`PolicyConfig` yields and which pi0's routing (`selvla.model.pi0`) fills at pi0's widths. Knows
nothing of fusion or actions.
"""

from dataclasses import dataclass

import torch
from torch import nn

from selvla.core.constants import ANCHOR_VIEW, STATE_DIM
from selvla.core.errors import InvalidValueError, check_name
from selvla.model.config import ROUTER_ACTIVATIONS, ROUTER_INPUTS, PolicyConfig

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


@dataclass(frozen=True)
class RouterConfig:
    """What a `CameraRouter` is built from, whichever model it sits in front of.

    Attributes:
        routed_views: the K-1 views it weighs, in the order of its weights.
        width: D of the view tokens and prompt tokens it reads (one width for both).
        hidden: hidden width of its MLP.
        inputs: a router input of `ROUTER_INPUTS` other than "none".
        activation / temperature: "softmax" or "sigmoid", and the divisor of the logits.
        anchor_view: the view it mean-pools, unless `inputs` is "external_prompt".
        state_dim: the state vector the "wrist_state" ablation reads.
    """

    routed_views: tuple[str, ...]
    width: int
    hidden: int
    inputs: str = "wrist_prompt"
    activation: str = "softmax"
    temperature: float = 1.0
    anchor_view: str = ANCHOR_VIEW
    state_dim: int = STATE_DIM

    def __post_init__(self) -> None:
        check_name("router input", self.inputs, [i for i in ROUTER_INPUTS if i != "none"])
        check_name("router activation", self.activation, ROUTER_ACTIVATIONS)
        if not self.routed_views:
            raise InvalidValueError("a router needs at least one routed view")
        if self.reads_view != self.anchor_view and self.reads_view not in self.routed_views:
            raise InvalidValueError(f"router {self.inputs!r} needs {self.reads_view!r} routed")
        if min(self.width, self.hidden, self.state_dim) <= 0 or self.temperature <= 0:
            raise InvalidValueError("router width, hidden, state_dim and temperature must be > 0")

    @property
    def reads_view(self) -> str:
        """The view whose tokens are mean-pooled."""
        return "external" if self.inputs == "external_prompt" else self.anchor_view

    @classmethod
    def of_policy(cls, config: PolicyConfig) -> "RouterConfig":
        """The router of a policy with `config.has_router`."""
        return cls(
            routed_views=config.routed_views,
            width=config.dims.width,
            hidden=config.dims.router_hidden,
            inputs=config.router,
            activation=config.router_activation,
            temperature=config.router_temperature,
            anchor_view=config.anchor_view,
            state_dim=config.state_dim,
        )


class CameraRouter(nn.Module):
    """Importance weights W ∈ R^(K-1) of the routed views."""

    def __init__(self, config: PolicyConfig | RouterConfig) -> None:
        super().__init__()
        if isinstance(config, PolicyConfig):
            config = RouterConfig.of_policy(config)
        width = config.width
        self.inputs = config.inputs
        self.activation = config.activation
        self.temperature = config.temperature
        self.reads_view = config.reads_view
        """The view whose tokens are mean-pooled."""
        if self.inputs == "wrist_state":
            self.state_proj = nn.Linear(config.state_dim, width)
            context = width
        else:
            self.prompt_pool = AttentionPool(width)
            context = self.prompt_pool.out_width
        self.mlp = nn.Sequential(
            nn.LayerNorm(context + width),
            nn.Linear(context + width, config.hidden),
            nn.GELU(),
            nn.Linear(config.hidden, len(config.routed_views)),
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
