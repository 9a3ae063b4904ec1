"""pi0's velocity and sampler in plain torch, straight from a LeRobot-layout state dict.

Written from LeRobot 0.6.2's `PI0Pytorch` / `PaliGemmaWithExpertModel` and the Gemma / SigLIP
equations, with no `transformers` module and nothing of `selvla.model.pi0`: RMSNorm x·(1 + w),
tanh-GELU gated MLP, RoPE (theta 10000) over the concatenated sequence, multi-query attention,
prompt embeddings × sqrt(D), unscaled image features, the big_vision block mask, positions =
cumsum(valid) - 1, and LeRobot's full joint pass (no KV cache) at every Euler step. It is a second
derivation to compare the library against, not LeRobot's own numbers.
"""

import math

import torch
import torch.nn.functional as F

VISION = "paligemma_with_expert.paligemma.model.vision_tower.vision_model."
LANGUAGE = "paligemma_with_expert.paligemma.model.language_model."
EXPERT = "paligemma_with_expert.gemma_expert.model."


def linear(x, sd, name):
    bias = sd.get(name + ".bias")
    return F.linear(x, sd[name + ".weight"], bias)


def attention(q, k, v, heads, scores_mask=None):
    """q: [B, Tq, heads·hd], k, v: [B, Tk, kv·hd] → [B, Tq, heads·hd] (kv heads repeated)."""
    b, tq, _ = q.shape
    q = q.view(b, tq, heads, -1).transpose(1, 2)
    hd = q.shape[-1]
    k = k.view(b, k.shape[1], -1, hd).transpose(1, 2)
    v = v.view(b, v.shape[1], -1, hd).transpose(1, 2)
    k = k.repeat_interleave(heads // k.shape[1], dim=1)
    v = v.repeat_interleave(heads // v.shape[1], dim=1)
    scores = q @ k.transpose(-1, -2) * hd**-0.5
    if scores_mask is not None:
        scores = scores.masked_fill(~scores_mask[:, None], -2.3819763e38)
    return (scores.softmax(-1) @ v).transpose(1, 2).reshape(b, tq, -1)


def siglip(sd, images, config):
    """images: [B, 3, S, S] → projected tokens [B, N, D]."""
    weight = sd[VISION + "embeddings.patch_embedding.weight"]
    bias = sd[VISION + "embeddings.patch_embedding.bias"]
    x = F.conv2d(images, weight, bias, stride=config.patch_size).flatten(2).transpose(1, 2)
    x = x + sd[VISION + "embeddings.position_embedding.weight"]
    width = x.shape[-1]
    for i in range(config.vision_depth):
        p = f"{VISION}encoder.layers.{i}."
        norm = lambda y, n, p=p: F.layer_norm(  # noqa: E731
            y, (width,), sd[p + n + ".weight"], sd[p + n + ".bias"], 1e-6
        )
        h = norm(x, "layer_norm1")
        q, k, v = (linear(h, sd, p + f"self_attn.{m}_proj") for m in "qkv")
        x = x + linear(attention(q, k, v, config.vision_heads), sd, p + "self_attn.out_proj")
        h = F.gelu(linear(norm(x, "layer_norm2"), sd, p + "mlp.fc1"), approximate="tanh")
        x = x + linear(h, sd, p + "mlp.fc2")
    x = F.layer_norm(
        x, (width,), sd[VISION + "post_layernorm.weight"], sd[VISION + "post_layernorm.bias"], 1e-6
    )
    return linear(x, sd, "paligemma_with_expert.paligemma.model.multi_modal_projector.linear")


def rms(x, weight):
    return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + 1e-6) * (1 + weight)


def rope(x, positions, heads):
    """x: [B, T, n·hd] → rotated, RoPE at theta 10000 on each head's halves."""
    b, t, _ = x.shape
    x = x.view(b, t, heads, -1)
    hd = x.shape[-1]
    inv = 1.0 / 10000 ** (torch.arange(0, hd, 2, dtype=torch.float32) / hd)
    angle = positions[..., None].float() * inv  # [B, T, hd / 2]
    cos, sin = (torch.cat([angle, angle], -1)[:, :, None] for angle in (angle.cos(), angle.sin()))
    rotated = torch.cat([-x[..., hd // 2 :], x[..., : hd // 2]], dim=-1)
    return (x * cos + rotated * sin).reshape(b, t, -1)


def joint_layers(sd, streams, mask, positions, config):
    """Both Gemmas over [prefix ; suffix], layer by layer, then each final norm."""
    prefixes = (LANGUAGE, EXPERT)
    for i in range(config.depth):
        qs, ks, vs = [], [], []
        for gemma, x in zip(prefixes, streams, strict=True):
            h = rms(x, sd[f"{gemma}layers.{i}.input_layernorm.weight"])
            for out, m in zip((qs, ks, vs), "qkv", strict=True):
                out.append(linear(h, sd, f"{gemma}layers.{i}.self_attn.{m}_proj"))
        q = rope(torch.cat(qs, 1), positions, config.heads)
        k = rope(torch.cat(ks, 1), positions, config.kv_heads)
        out = attention(q, k, torch.cat(vs, 1), config.heads, mask)
        new, start = [], 0
        for gemma, x in zip(prefixes, streams, strict=True):
            p = f"{gemma}layers.{i}."
            x = x + linear(out[:, start : start + x.shape[1]], sd, p + "self_attn.o_proj")
            start += x.shape[1]
            h = rms(x, sd[p + "post_attention_layernorm.weight"])
            gate = F.gelu(linear(h, sd, p + "mlp.gate_proj"), approximate="tanh")
            new.append(x + linear(gate * linear(h, sd, p + "mlp.up_proj"), sd, p + "mlp.down_proj"))
        streams = new
    return [rms(x, sd[g + "norm.weight"]) for g, x in zip(prefixes, streams, strict=True)]


def velocity(sd, config, obs, x_t, t):
    """LeRobot's PI0Pytorch.forward up to action_out_proj: v [B, H, A]."""
    views = obs.images.shape[1]
    images = [siglip(sd, obs.images[:, v], config) for v in range(views)]
    prompt = sd[LANGUAGE + "embed_tokens.weight"][obs.tokens] * math.sqrt(config.width)
    prefix = torch.cat([*images, prompt], dim=1)
    n = images[0].shape[1]
    valid = torch.cat([obs.image_masks.repeat_interleave(n, 1), obs.token_mask], dim=1)
    half = config.expert_width // 2
    period = config.min_period * (config.max_period / config.min_period) ** torch.linspace(
        0, 1, half, dtype=torch.float64
    )
    angle = t.double()[:, None] / period * 2 * math.pi
    time = torch.cat([angle.sin(), angle.cos()], -1).float()
    actions = linear(x_t, sd, "action_in_proj")
    mixed = torch.cat([actions, time[:, None].expand_as(actions)], -1)
    mixed = linear(F.silu(linear(mixed, sd, "action_time_mlp_in")), sd, "action_time_mlp_out")
    suffix = torch.cat([linear(obs.state, sd, "state_proj")[:, None], mixed], dim=1)
    horizon = x_t.shape[1]
    valid = torch.cat([valid, torch.ones(len(valid), 1 + horizon, dtype=torch.bool)], dim=1)
    block = torch.cumsum(torch.tensor([0] * prefix.shape[1] + [1, 1] + [0] * (horizon - 1)), 0)
    mask = (block[None, :] <= block[:, None])[None] & valid[:, None] & valid[:, :, None]
    positions = torch.cumsum(valid.long(), 1) - 1
    _, suffix_out = joint_layers(sd, [prefix, suffix], mask, positions, config)
    return linear(suffix_out[:, -horizon:], sd, "action_out_proj")


def sample(sd, config, obs, noise):
    """LeRobot's Euler loop: 10 steps, t = 1 + i·dt, x ← x + dt·v, dt = -1 / steps."""
    dt = -1.0 / config.flow_steps
    x = noise
    for i in range(config.flow_steps):
        t = torch.full((len(noise),), 1.0 + i * dt)
        x = x + dt * velocity(sd, config, obs, x, t)
    return x
