"""The routed pi0: one fused view in the prefix, the pass-through init, gating, hard skipping.

Reference formulas, written out here apart from the library (views in the order wrist,
external, thermal, tactile; D the VLM width; W = [W_0 | W_1 | W_2 | W_3] the projection's
columns, one D-wide block per view):

    F_v     = projector(SigLIP(image_v))                          [B, N, D]   (embed_images)
    w       = router(F_wrist, embed(prompt), prompt mask, state, available)   [B, 3]
    F_fused = F_wrist W_0ᵀ + Σ_{v ≥ 1} (γ_v ⊙ w_v F_v) W_vᵀ + b               [B, N, D]
    prefix  = [F_fused ; embed(prompt)]                                       [B, N + L, D]

At init W = [I | 0 | 0 | 0] and b = 0, so F_fused = F_wrist: pi0 on the wrist view alone.
"""

import dataclasses

import pytest
import torch

from selvla.core.errors import InvalidValueError
from selvla.model.pi0 import (
    PI0_SIZES,
    Pi0Observation,
    Pi0RoutingConfig,
    RoutedPi0Model,
    load_pi0,
    save_pi0,
)

ROUTING = Pi0RoutingConfig(router_hidden=16)
VIEWS = len(ROUTING.views)
BATCH = 2
"""`make_observation`'s batch; its prompt has PROMPT tokens."""
PROMPT = 5
TOWARDS_THERMAL = [-4.0, 4.0, -4.0]
"""Router logits that give thermal ~all the weight: external and tactile get 3e-4 each."""


def routed_from(pi0, tmp_path):
    """A routed pi0 loaded from `pi0`'s LeRobot checkpoint: its router and fusion at init."""
    path = tmp_path / "pi0.safetensors"
    save_pi0(pi0, path)
    config = pi0.config
    heads = config.vision_heads
    model = load_pi0(path, routing=ROUTING, horizon=config.horizon, vision_heads=heads)
    assert isinstance(model, RoutedPi0Model)
    return model.eval()


def steer(model, logits):
    """Make the router output `logits` whatever it reads."""
    with torch.no_grad():
        model.router.mlp[-1].weight.zero_()
        model.router.mlp[-1].bias.copy_(torch.tensor(logits))


def only_view(obs, view):
    return dataclasses.replace(
        obs, images=obs.images[:, view : view + 1], image_masks=obs.image_masks[:, view : view + 1]
    )


class EncodedImages:
    """Counts the images each SigLIP call of `model` encodes."""

    def __init__(self, model):
        self.calls = []
        self._handle = model.vlm.vision_tower.register_forward_pre_hook(
            lambda _module, _args, kwargs: self.calls.append(len(kwargs["pixel_values"])),
            with_kwargs=True,
        )

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self._handle.remove()


def test_the_prefix_holds_one_fused_view_instead_of_every_view(
    tiny_model, tiny_config, make_observation, tmp_path
):
    model = routed_from(tiny_model, tmp_path)
    obs = make_observation(views=VIEWS)
    n = tiny_config.image_tokens
    with torch.no_grad():
        prefix = model.route_prefix(obs)
        static, _ = tiny_model.embed_prefix(obs)  # pi0's own prefix: every view in sequence
    assert prefix.tokens.shape == (BATCH, n + PROMPT, tiny_config.width)
    assert prefix.valid.shape == (BATCH, n + PROMPT) and bool(prefix.valid.all())
    assert static.shape[1] == VIEWS * n + PROMPT


def test_at_pi0_size_the_fused_view_is_siglips_256_tokens():
    config = PI0_SIZES["pi0"]
    with torch.device("meta"):  # 3.3B parameters, no memory
        model = RoutedPi0Model(config).eval()
        side = config.image_size
        obs = Pi0Observation(
            images=torch.zeros(1, VIEWS, 3, side, side),
            image_masks=torch.ones(1, VIEWS, dtype=torch.bool),
            tokens=torch.zeros(1, 48, dtype=torch.long),
            token_mask=torch.ones(1, 48, dtype=torch.bool),
            state=torch.zeros(1, config.state_dim),
        )
        prefix = model.route_prefix(obs)
    assert config.image_tokens == 256
    assert prefix.tokens.shape == (1, 256 + 48, config.width)


@torch.no_grad()
def test_at_init_the_routed_pi0_is_pi0_on_the_wrist_view_alone(
    tiny_model, make_observation, noise, tmp_path
):
    model = routed_from(tiny_model, tmp_path)
    obs = make_observation(views=VIEWS)
    other = make_observation(seed=5, views=VIEWS)
    others_changed = dataclasses.replace(
        obs, images=torch.cat([obs.images[:, :1], other.images[:, 1:]], dim=1)
    )
    wrist = only_view(obs, 0)
    fused = model.route_prefix(obs).tokens[:, : tiny_model.config.image_tokens]
    assert torch.equal(fused, model.embed_images(obs.images[:, 0]))  # [I | 0] is exact
    t = torch.tensor([0.7, 0.2])
    torch.testing.assert_close(model(obs, noise, t), tiny_model(wrist, noise, t))
    chunk = model.sample_actions(obs, noise)
    torch.testing.assert_close(chunk, tiny_model.sample_actions(wrist, noise))
    torch.testing.assert_close(model.sample_actions(others_changed, noise), chunk)


@torch.no_grad()
def test_the_fused_view_is_the_gated_channel_projection(
    random_routed, tiny_config, make_observation
):
    model = random_routed()
    obs = make_observation(views=VIEWS)
    features = [model.embed_images(obs.images[:, v]) for v in range(VIEWS)]
    prompt = model.vlm.language_model.embed_tokens(obs.tokens)
    available = obs.image_masks[:, 1:]
    weights, _ = model.router(features[0], prompt, obs.token_mask, obs.state, available)
    width = tiny_config.width
    project, gamma = model.fusion.project, model.fusion.gamma
    expected = features[0] @ project.weight[:, :width].T + project.bias
    for v in range(1, VIEWS):
        gated = gamma[v - 1] * weights[:, v - 1, None, None] * features[v]
        expected = expected + gated @ project.weight[:, v * width : (v + 1) * width].T
    prefix = model.route_prefix(obs)
    torch.testing.assert_close(prefix.weights, weights)
    torch.testing.assert_close(prefix.tokens[:, : tiny_config.image_tokens], expected)
    torch.testing.assert_close(prefix.tokens[:, tiny_config.image_tokens :], prompt)


@torch.no_grad()
def test_gates_change_the_chunk_once_the_fusion_weights_are_not_zero(
    tiny_model, make_observation, noise, tmp_path
):
    model = routed_from(tiny_model, tmp_path)
    obs = make_observation(views=VIEWS)

    def chunk(logits):
        steer(model, logits)
        return model.sample_actions(obs, noise)

    assert torch.equal(chunk(TOWARDS_THERMAL), chunk([-4.0, -4.0, 4.0]))  # at init: no effect
    with torch.no_grad():
        routed_columns = model.fusion.project.weight[:, tiny_model.config.width :]
        routed_columns.copy_(torch.randn(routed_columns.shape) * 0.3)
    assert (chunk(TOWARDS_THERMAL) - chunk([-4.0, -4.0, 4.0])).abs().max() > 1e-3


def test_at_init_the_action_loss_reaches_the_routed_columns_but_not_yet_the_router(
    tiny_model, make_observation, noise, tmp_path
):
    model = routed_from(tiny_model, tmp_path).train()
    obs = make_observation(views=VIEWS)
    actions = torch.randn(noise.shape, generator=torch.Generator().manual_seed(3))
    model.compute_loss(obs, actions, noise, torch.tensor([0.7, 0.2])).mean().backward()
    width = tiny_model.config.width
    assert model.fusion.project.weight.grad[:, width:].abs().max() > 0
    assert all(not p.grad.any() for p in model.router.parameters())  # through zero columns


@torch.no_grad()
def test_hard_skipping_never_encodes_a_skipped_view(random_routed, make_observation, noise):
    model = random_routed(skip_threshold=0.1).eval()
    steer(model, TOWARDS_THERMAL)  # external and tactile under the threshold
    obs = make_observation(views=VIEWS)
    with EncodedImages(model) as encoded:
        chunk = model.sample_actions(obs, noise)
    assert encoded.calls == [BATCH, BATCH]  # the wrist (the router reads it), then thermal
    images = obs.images.clone()
    images[:, [1, 3]] = float("nan")  # a skipped view's pixels are never read
    unread = model.sample_actions(dataclasses.replace(obs, images=images), noise)
    assert torch.equal(unread, chunk)


@torch.no_grad()
def test_hard_skipping_equals_the_soft_path_with_fewer_images(random_routed, make_observation):
    # Sigmoid weights: a softmax would renormalise sample 1's onto external and tactile.
    model = random_routed(router_activation="sigmoid").eval()
    steer(model, TOWARDS_THERMAL)
    obs = make_observation(views=VIEWS)
    masks = obs.image_masks.clone()
    masks[1, 2] = False  # sample 1 has no thermal image: weight 0, not encoded
    obs = dataclasses.replace(obs, image_masks=masks)
    with EncodedImages(model) as hard:
        skipped = model.route_prefix(obs, skip_threshold=0.1, hard=True)
    with EncodedImages(model) as soft:
        encoded = model.route_prefix(obs, skip_threshold=0.1, hard=False)
    assert hard.calls == [BATCH, 1] and soft.calls == [BATCH, (VIEWS - 1) * BATCH]
    assert skipped.weights[1, 1] == 0 and (skipped.weights[:, [0, 2]] == 0).all()
    torch.testing.assert_close(skipped.tokens, encoded.tokens)


@torch.no_grad()
def test_with_every_routed_view_under_the_threshold_only_the_wrist_is_encoded(
    random_routed, make_observation, noise
):
    model = random_routed(router_activation="sigmoid", skip_threshold=0.1).eval()
    steer(model, [-10.0, -10.0, -10.0])
    obs = make_observation(views=VIEWS)
    with EncodedImages(model) as encoded:
        model.sample_actions(obs, noise)
    assert encoded.calls == [BATCH]


@torch.no_grad()
def test_the_external_prompt_router_encodes_the_external_view_first(
    random_routed, make_observation
):
    model = random_routed(router="external_prompt").eval()
    steer(model, TOWARDS_THERMAL)
    obs = make_observation(views=VIEWS)
    with EncodedImages(model) as encoded:
        prefix = model.route_prefix(obs, skip_threshold=0.1, hard=True)
    assert encoded.calls == [2 * BATCH, BATCH]  # wrist and external, then thermal
    features = model.embed_images(obs.images[:, 1])
    prompt = model.vlm.language_model.embed_tokens(obs.tokens)
    weights, _ = model.router(features, prompt, obs.token_mask, obs.state, obs.image_masks[:, 1:])
    torch.testing.assert_close(prefix.weights, torch.where(weights < 0.1, 0.0, weights))


def test_an_observation_with_another_number_of_views_is_named(
    random_routed, make_observation, noise
):
    model = random_routed()
    with pytest.raises(InvalidValueError, match=r"expected 4 views \('wrist', 'external'"):
        model.sample_actions(make_observation(views=2), noise)
