"""FLOP counts of pi0 chunks: the components add up, skipping saves exactly the skipped images,
and the meta device counts what real tensors count (so pi0-size figures need no memory)."""

import pytest
import torch
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from selvla.model.pi0 import Pi0Model, RoutedPi0Model
from selvla.model.pi0.flops import count_chunk_flops, meta_observation

VIEWS = 4


def real_observation(config, views=VIEWS, prompt_tokens=5):
    """`meta_observation`'s shapes with real values."""
    meta = meta_observation(config, views, prompt_tokens=prompt_tokens)
    g = torch.Generator().manual_seed(0)
    return type(meta)(
        images=torch.rand(meta.images.shape, generator=g) * 2 - 1,
        image_masks=torch.ones(meta.image_masks.shape, dtype=torch.bool),
        tokens=torch.randint(0, config.vocab_size, meta.tokens.shape, generator=g),
        token_mask=torch.ones(meta.token_mask.shape, dtype=torch.bool),
        state=torch.randn(meta.state.shape, generator=g),
    )


def whole_chunk_flops(model, obs):
    noise = torch.zeros(len(obs.state), model.config.horizon, model.config.action_dim)
    counter = FlopCounterMode(display=False)
    with sdpa_kernel(SDPBackend.MATH), counter:
        model.sample_actions(obs, noise)
    return counter.get_total_flops()


@pytest.mark.parametrize("routed", [False, True])
def test_the_components_add_up_to_the_whole_chunk(tiny_model, random_routed, routed):
    model = random_routed().eval() if routed else tiny_model
    obs = real_observation(model.config, VIEWS if routed else 2)
    flops = count_chunk_flops(model, obs)
    parts = ("encoders", "router_gating", "backbone", "action_expert")
    assert flops["total"] == sum(flops[p] for p in parts) == whole_chunk_flops(model, obs)
    assert all(flops[p] > 0 for p in parts if routed or p != "router_gating")
    assert flops["prefix_tokens"] == (1 if routed else 2) * model.config.image_tokens + 5


def test_skipping_two_views_saves_exactly_their_encoder_flops(random_routed, tiny_config):
    obs = real_observation(tiny_config)
    every = count_chunk_flops(random_routed().eval(), obs)
    skipping = random_routed(skip_threshold=0.1).eval()
    with torch.no_grad():  # all the weight on thermal: external and tactile are skipped
        skipping.router.mlp[-1].weight.zero_()
        skipping.router.mlp[-1].bias.copy_(torch.tensor([-4.0, 4.0, -4.0]))
    skipped = count_chunk_flops(skipping, obs)
    per_image = every["encoders"] // VIEWS
    assert (every["images_encoded"], skipped["images_encoded"]) == (VIEWS, VIEWS - 2)
    assert skipped["encoders"] == every["encoders"] - 2 * per_image
    assert skipped["prefix"] == every["prefix"] - 2 * per_image


@pytest.mark.parametrize("routed", [False, True])
def test_the_meta_device_counts_what_real_tensors_count(tiny_config, routed):
    build = RoutedPi0Model if routed else Pi0Model
    with torch.device("meta"):
        meta_obs = meta_observation(tiny_config, VIEWS, prompt_tokens=5)
        meta = count_chunk_flops(build(tiny_config).eval(), meta_obs)
    real = count_chunk_flops(build(tiny_config).eval(), real_observation(tiny_config))
    assert meta == real
