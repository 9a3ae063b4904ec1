"""The action expert (pi0): its own transformer weights over the noisy action chunk.

Layer l of the expert attends to the action tokens and to the keys and values that backbone
layer l computed for the prefix; the prefix never attends back. Owns the action and time
embeddings and the velocity head. Knows nothing of images, prompts or routing.
"""

import torch
import torch.nn.functional as F
from torch import nn

from selvla.model.backbone import KVCache
from selvla.model.config import ModelSize
from selvla.model.time_embedding import TIME_PERIODS, time_embedding
from selvla.model.transformer import GatedMLP, RMSNorm, attend, split_heads


class ExpertLayer(nn.Module):
    """Pre-RMSNorm block whose attention reads [prefix keys/values ; its own]."""

    def __init__(self, dims: ModelSize) -> None:
        super().__init__()
        self.heads, self.kv_heads = dims.heads, dims.kv_heads
        w = dims.expert_width
        self.input_norm = RMSNorm(w)
        self.q_proj = nn.Linear(w, dims.heads * dims.head_dim, bias=False)
        self.k_proj = nn.Linear(w, dims.kv_heads * dims.head_dim, bias=False)
        self.v_proj = nn.Linear(w, dims.kv_heads * dims.head_dim, bias=False)
        self.o_proj = nn.Linear(dims.heads * dims.head_dim, w, bias=False)
        self.mlp_norm = RMSNorm(w)
        self.mlp = GatedMLP(w, dims.expert_mlp)

    def forward(
        self,
        x: torch.Tensor,
        prefix_kv: tuple[torch.Tensor, torch.Tensor],
        key_mask: torch.Tensor,
    ) -> torch.Tensor:
        """x: [B, H, W]; prefix_kv: [B, kv_heads, N, hd] each; key_mask: [B, N + H] → [B, H, W]."""
        h = self.input_norm(x)
        q = split_heads(self.q_proj(h), self.heads)
        k = torch.cat([prefix_kv[0], split_heads(self.k_proj(h), self.kv_heads)], dim=2)
        v = torch.cat([prefix_kv[1], split_heads(self.v_proj(h), self.kv_heads)], dim=2)
        x = x + self.o_proj(attend(q, k, v, key_mask))
        return x + self.mlp(self.mlp_norm(x))


class ActionExpert(nn.Module):
    """Velocity field v(x_t, t | prefix) of flow matching over an action chunk."""

    def __init__(self, dims: ModelSize, horizon: int, action_dim: int) -> None:
        super().__init__()
        w = dims.expert_width
        self.width = w
        self.action_in = nn.Linear(action_dim, w)
        self.time_mlp_in = nn.Linear(2 * w, w)
        self.time_mlp_out = nn.Linear(w, w)
        self.position = nn.Parameter(torch.randn(1, horizon, w) * 0.02)
        self.layers = nn.ModuleList(ExpertLayer(dims) for _ in range(dims.depth))
        self.norm = RMSNorm(w)
        self.action_out = nn.Linear(w, action_dim)

    def forward(
        self, noisy: torch.Tensor, t: torch.Tensor, cache: KVCache, prefix_mask: torch.Tensor
    ) -> torch.Tensor:
        """noisy x_t: [B, H, A]; t: [B]; cache: from `Backbone`; prefix_mask: [B, N].

        Returns the velocity v [B, H, A].
        """
        time = time_embedding(t, self.width, *TIME_PERIODS)[:, None].expand(-1, noisy.shape[1], -1)
        x = torch.cat([self.action_in(noisy), time], dim=-1)
        x = self.time_mlp_out(F.silu(self.time_mlp_in(x))) + self.position
        ones = torch.ones(noisy.shape[:2], dtype=torch.bool, device=noisy.device)
        key_mask = torch.cat([prefix_mask, ones], dim=1)
        for layer, prefix_kv in zip(self.layers, cache, strict=True):
            x = layer(x, prefix_kv, key_mask)
        return self.action_out(self.norm(x))
