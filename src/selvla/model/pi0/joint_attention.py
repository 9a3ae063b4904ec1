"""Joint attention of pi0's two transformers, layer by layer (LeRobot's PaliGemmaWithExpertModel).

The VLM and the action expert are two `transformers` `GemmaModel`s of equal depth and attention
shape but different widths. In layer l each runs its own `GemmaDecoderLayer` on its own tokens:
its input RMSNorm and q/k/v projections; one attention then runs over the concatenated sequence
under pi0's mask, with the VLM's rotary embedding; each takes its own slice of the output through
its own o_proj, residual, post-attention RMSNorm, MLP and residual. A stream may be absent: the
prefix alone fills the KV cache, and the suffix alone reads it at every Euler step. The layers'
submodules and `transformers`' RoPE and eager attention do the work; nothing is re-implemented.
Knows nothing of images, prompts, actions or time.
"""

from collections.abc import Sequence

import torch
from torch.utils.checkpoint import checkpoint
from transformers.models.gemma.modeling_gemma import (
    GemmaDecoderLayer,
    GemmaModel,
    apply_rotary_pos_emb,
    eager_attention_forward,
)

from selvla.model.pi0.attention_masks import additive_mask

LayerKV = tuple[torch.Tensor, torch.Tensor]
"""Keys and values of one layer, [B, kv_heads, T, head_dim] each, keys already rotated."""
KVCache = list[LayerKV]
"""One `LayerKV` per layer: what the prefix leaves for the suffix."""
Streams = list[torch.Tensor | None]
"""Hidden states per model, [B, T_i, width_i], None where a model has no tokens in this pass."""


def _project(layer: GemmaDecoderLayer, hidden: torch.Tensor) -> list[torch.Tensor]:
    """hidden: [B, T, W] → q [B, heads, T, hd], k and v [B, kv_heads, T, hd]."""
    attention = layer.self_attn
    normed = layer.input_layernorm(hidden)
    shape = (*hidden.shape[:-1], -1, attention.head_dim)
    projections = (attention.q_proj, attention.k_proj, attention.v_proj)
    return [p(normed).view(shape).transpose(1, 2) for p in projections]


def joint_layer(
    layers: Sequence[GemmaDecoderLayer],
    streams: Streams,
    mask: torch.Tensor,
    rotary: tuple[torch.Tensor, torch.Tensor],
    past: LayerKV | None,
) -> tuple[Streams, LayerKV]:
    """One layer of every present stream.

    layers: layer l of each model; streams: as `Streams`, T = sum of the present T_i;
    mask: [B, 1, T, T_past + T] additive; rotary: (cos, sin) [B, T, hd] at the tokens' positions;
    past: the cached prefix keys and values of this layer, or None.
    Returns (the new streams, this call's own keys and values [B, kv_heads, T, hd]).
    """
    present = [(layer, x) for layer, x in zip(layers, streams, strict=True) if x is not None]
    projected = [_project(layer, x) for layer, x in present]
    q, k, v = (torch.cat(parts, dim=2) for parts in zip(*projected, strict=True))
    q, k = apply_rotary_pos_emb(q, k, *rotary)
    keys, values = (
        (k, v) if past is None else (torch.cat([past[0], k], 2), torch.cat([past[1], v], 2))
    )
    attention = present[0][0].self_attn  # every stream has the same heads and head_dim
    out, _ = eager_attention_forward(attention, q, keys, values, mask, scaling=attention.scaling)
    out = out.flatten(2)  # [B, T, heads * hd]
    new: Streams = []
    start = 0
    for layer, x in zip(layers, streams, strict=True):
        if x is None:
            new.append(None)
            continue
        own = out[:, start : start + x.shape[1]]
        start += x.shape[1]
        x = x + layer.self_attn.o_proj(own.to(x.dtype))
        new.append(x + layer.mlp(layer.post_attention_layernorm(x)))
    return new, (k, v)


def joint_forward(
    models: Sequence[GemmaModel],
    streams: Streams,
    mask: torch.Tensor,
    positions: torch.Tensor,
    cache: KVCache | None = None,
    recompute: bool = False,
) -> tuple[Streams, KVCache]:
    """Every layer of the VLM and the expert, then each model's final RMSNorm.

    models: (VLM, expert); streams: as `Streams`; mask: [B, T, T_past + T] bool (query, key);
    positions: [B, T] long RoPE positions of the present tokens; cache: the prefix's keys and
    values when the prefix itself is absent (the Euler step), else None. recompute: gradient
    checkpointing, one layer at a time (its activations are recomputed in the backward pass
    instead of kept, as LeRobot's pi0 does with `gradient_checkpointing`).
    Returns (the normed streams, the keys and values this call computed, one per layer).
    """
    first = next(x for x in streams if x is not None)
    additive = additive_mask(mask, first.dtype)
    rotary = models[0].rotary_emb(first, positions)
    new_cache: KVCache = []
    layer_pairs = zip(*(model.layers for model in models), strict=True)
    for index, layers in enumerate(layer_pairs):
        past = None if cache is None else cache[index]
        if recompute:
            streams, kv = checkpoint(
                joint_layer, layers, streams, additive, rotary, past, use_reentrant=False
            )
        else:
            streams, kv = joint_layer(layers, streams, additive, rotary, past)
        new_cache.append(kv)
    normed = [None if x is None else m.norm(x) for m, x in zip(models, streams, strict=True)]
    return normed, new_cache
