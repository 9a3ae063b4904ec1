"""FLOPs of one pi0 action chunk per component, counted on the meta device at any size.

Owns the split of `Pi0Model.sample_actions` (and the routed model's) into encoders (SigLIP and
PaliGemma's projector), router + gating/fusion, backbone (the Gemma VLM filling the prefix's KV
cache) and action expert (the `flow_steps` suffix passes that read it), counted with
`torch.utils.flop_counter.FlopCounterMode` phase by phase: the prefix, the cache, the sampler.
On meta tensors nothing is allocated, so pi0's own 3.3B parameters cost no memory; they carry no
values either, so a routed model encodes every view there: a skipped view saves exactly its
images' encoder FLOPs (`encoders / images_encoded` each), which the tests check at tiny size on
real tensors. Knows nothing of files, policies or wall time.
"""

import torch
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from selvla.model.pi0.config import Pi0Config
from selvla.model.pi0.model import Pi0Model
from selvla.model.pi0.observation import Pi0Observation
from selvla.model.pi0.routed_model import RoutedPi0Model

COMPONENTS = ("encoders", "router_gating", "backbone", "action_expert")
"""encoders + router_gating + backbone = the prefix, computed once per chunk."""
ENCODER_MODULES = ("SiglipVisionModel", "PaliGemmaMultiModalProjector")
ROUTING_MODULES = ("CameraRouter", "GatedChannelFusion")
PROMPT_TOKENS = 48
"""LeRobot's pi0 tokenizer_max_length: prompts are padded to it."""


def _counter() -> FlopCounterMode:
    return FlopCounterMode(display=False, depth=1)


def _by_module(counter: FlopCounterMode, names: tuple[str, ...]) -> int:
    counts = counter.get_flop_counts()
    return sum(sum(counts.get(name, {}).values()) for name in names)


def meta_observation(
    config: Pi0Config, views: int, batch: int = 1, prompt_tokens: int = PROMPT_TOKENS
) -> Pi0Observation:
    """An observation of `views` present cameras and a full prompt, on the meta device."""
    side = config.image_size
    with torch.device("meta"):
        return Pi0Observation(
            images=torch.zeros(batch, views, 3, side, side),
            image_masks=torch.ones(batch, views, dtype=torch.bool),
            tokens=torch.zeros(batch, prompt_tokens, dtype=torch.long),
            token_mask=torch.ones(batch, prompt_tokens, dtype=torch.bool),
            state=torch.zeros(batch, config.state_dim),
        )


def count_chunk_flops(model: Pi0Model, obs: Pi0Observation) -> dict[str, int]:
    """FLOPs of one `model.sample_actions(obs, noise)` per component, plus "prefix", "total",
    "router" (the router's share of router_gating), "images_encoded" (SigLIP inputs) and
    "prefix_tokens"; works on meta tensors.

    A routed model routes as `sample_actions` does (hard skipping at its `skip_threshold`).
    """
    c = model.config
    noise = torch.zeros(len(obs.state), c.horizon, c.action_dim, device=obs.state.device)
    images: list[int] = []
    hook = model.vlm.vision_tower.register_forward_pre_hook(
        lambda _m, _args, kwargs: images.append(len(kwargs["pixel_values"])), with_kwargs=True
    )
    # The math kernel decomposes SigLIP's attention into matmuls the counter sees on every
    # device (as `selvla.model.profiling` does); Gemma's eager attention is matmuls already.
    try:
        with torch.no_grad(), sdpa_kernel(SDPBackend.MATH):
            with _counter() as prefix_count:
                if isinstance(model, RoutedPi0Model):
                    routed = model.route_prefix(obs, model.routing.skip_threshold, hard=True)
                    prefix, valid = routed.tokens, routed.valid
                else:
                    prefix, valid = model.embed_prefix(obs)
            with _counter() as cache_count:
                model.prefix_cache(prefix, valid)
            with _counter() as chunk_count:  # the cache again, then the Euler steps
                model.sample_from_prefix(prefix, valid, obs.state, noise)
    finally:
        hook.remove()
    flops = {
        "encoders": _by_module(prefix_count, ENCODER_MODULES),
        "router_gating": _by_module(prefix_count, ROUTING_MODULES),
        "backbone": cache_count.get_total_flops(),
        "action_expert": chunk_count.get_total_flops() - cache_count.get_total_flops(),
    }
    # The rest of the prefix's embedding (prompt look-up) is no matmul; counted if it were.
    embedding = prefix_count.get_total_flops() - flops["encoders"] - flops["router_gating"]
    flops["backbone"] += embedding
    flops["prefix"] = flops["encoders"] + flops["router_gating"] + flops["backbone"]
    flops["total"] = flops["prefix"] + flops["action_expert"]
    flops["router"] = _by_module(prefix_count, ROUTING_MODULES[:1])
    flops["images_encoded"] = sum(images)
    flops["prefix_tokens"] = prefix.shape[1]
    return flops
