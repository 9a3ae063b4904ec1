"""The backbone ("VLM"): a transformer over the prefix [image tokens, prompt tokens, state].

Owns the prefix layers and the per-layer key/value cache the action expert reads. The prefix is
bidirectional within itself and never sees the action tokens (pi0's prefix-LM mask), so it is
computed once per action chunk and reused by every flow-matching step. Knows nothing of views,
routing or actions.
"""

import torch
from torch import nn

from selvla.model.config import ModelSize
from selvla.model.transformer import GatedMLP, RMSNorm, attend, split_heads

KVCache = list[tuple[torch.Tensor, torch.Tensor]]
"""Per layer: keys and values [B, kv_heads, N_prefix, head_dim]."""


class BackboneLayer(nn.Module):
    """Pre-RMSNorm attention + GeGLU block that also returns its keys and values.

    With `kv_only` (the last layer) it builds only the key/value projections: nothing reads the
    prefix's final hidden states, only the expert reads that layer's keys and values.
    """

    def __init__(self, dims: ModelSize, kv_only: bool = False) -> None:
        super().__init__()
        self.heads, self.kv_heads = dims.heads, dims.kv_heads
        self.kv_only = kv_only
        attn = dims.heads * dims.head_dim
        kv = dims.kv_heads * dims.head_dim
        self.input_norm = RMSNorm(dims.width)
        self.k_proj = nn.Linear(dims.width, kv, bias=False)
        self.v_proj = nn.Linear(dims.width, kv, bias=False)
        if not kv_only:
            self.q_proj = nn.Linear(dims.width, attn, bias=False)
            self.o_proj = nn.Linear(attn, dims.width, bias=False)
            self.mlp_norm = RMSNorm(dims.width)
            self.mlp = GatedMLP(dims.width, dims.mlp)

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """x: [B, N, D], mask: [B, N] bool → (x [B, N, D], (k, v) [B, kv_heads, N, hd])."""
        h = self.input_norm(x)
        k = split_heads(self.k_proj(h), self.kv_heads)
        v = split_heads(self.v_proj(h), self.kv_heads)
        if self.kv_only:
            return x, (k, v)
        q = split_heads(self.q_proj(h), self.heads)
        x = x + self.o_proj(attend(q, k, v, mask))
        return x + self.mlp(self.mlp_norm(x)), (k, v)


class Backbone(nn.Module):
    """`depth` layers over the prefix; returns the KV cache of every layer."""

    def __init__(self, dims: ModelSize) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            BackboneLayer(dims, kv_only=i == dims.depth - 1) for i in range(dims.depth)
        )

    def forward(self, prefix: torch.Tensor, mask: torch.Tensor) -> KVCache:
        """prefix: [B, N, D], mask: [B, N] bool (False = padding) → KV cache of `depth` layers."""
        cache: KVCache = []
        x = prefix
        for layer in self.layers:
            x, kv = layer(x, mask)
            cache.append(kv)
        return cache
