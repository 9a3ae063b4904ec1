"""Invariants over every preset (tiny size) plus routing, skipping, masks and bad input."""

import pytest
import torch

from selvla.core.constants import (
    ACTION,
    CAMERA_LABELS,
    OBS_STATE,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.errors import InvalidValueError
from selvla.model import POLICY_PRESETS, Policy, policy_config
from selvla.model.profiling import synthetic_batch

ROUTERS = [n for n, c in POLICY_PRESETS.items() if c.has_router]


def make(name, normalizer, **overrides):
    torch.manual_seed(0)
    return Policy(policy_config(name, size="tiny", horizon=6, **overrides), normalizer)


def obs_of(batch):
    return {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}


def count_calls(module):
    calls = []
    handle = module.register_forward_hook(lambda *_: calls.append(1))
    return calls, handle


@pytest.mark.parametrize("name", list(POLICY_PRESETS))
def test_every_preset_trains_and_predicts_with_the_contract_shapes(name, normalizer, generator):
    policy = make(name, normalizer)
    batch = synthetic_batch(policy.config, 3, generator=generator)
    seen = []
    handle = policy.backbone.register_forward_pre_hook(lambda _m, args: seen.append(args[0].shape))
    loss, metrics = policy.compute_loss(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert isinstance(metrics["loss_action"], float) and metrics["loss"] == pytest.approx(
        loss.item()
    )
    if policy.config.has_router:
        assert {"loss_routing", "router_accuracy"} <= set(metrics)
    actions, weights = policy.predict_action_chunk(obs_of(batch))
    handle.remove()
    assert actions.shape == (3, 6, 7) and actions.dtype == torch.float32
    assert (weights is None) == (not policy.config.has_router)
    if weights is not None:
        assert weights.shape == (3, 3)
    assert seen[0][1] == seen[1][1] == policy.num_prefix_tokens


def test_channel_fusion_shows_the_backbone_one_view_of_tokens(normalizer):
    static, routed = make("static_multimodal", normalizer), make("router_wrist_prompt", normalizer)
    n = static.config.dims.tokens_per_view
    assert static.num_prefix_tokens - routed.num_prefix_tokens == 3 * n


@pytest.mark.parametrize("name", ROUTERS)
def test_the_router_gets_gradient_from_the_action_loss_alone(name, normalizer, generator):
    policy = make(name, normalizer, routing_loss_weight=0.0)
    batch = synthetic_batch(policy.config, 4, generator=generator)
    del batch[CAMERA_LABELS]  # the "no labels" ablation
    loss, metrics = policy.compute_loss(batch)
    assert "loss_routing" not in metrics
    loss.backward()
    for param_name, param in policy.router.named_parameters():
        assert param.grad is not None and param.grad.abs().sum() > 0, param_name
    assert policy.fusion.gamma.grad.abs().sum() > 0


def test_the_routing_loss_adds_lambda_times_focal(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer, routing_loss_weight=0.1)
    batch = synthetic_batch(policy.config, 4, generator=generator)
    torch.manual_seed(1)
    loss, metrics = policy.compute_loss(batch)
    assert loss.item() == pytest.approx(
        metrics["loss_action"] + 0.1 * metrics["loss_routing"], rel=1e-5
    )


def test_every_parameter_learns(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer)
    loss, _ = policy.compute_loss(synthetic_batch(policy.config, 2, generator=generator))
    loss.backward()
    frozen = [n for n, p in policy.named_parameters() if p.grad is None]
    assert frozen == []


def test_supervised_routing_without_labels_is_a_clear_error(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer)
    batch = synthetic_batch(policy.config, 2, generator=generator)
    del batch[CAMERA_LABELS]
    with pytest.raises(InvalidValueError, match="routing_loss_weight"):
        policy.compute_loss(batch)


def test_the_prefix_is_computed_once_per_chunk(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer).eval()
    backbone_calls, h1 = count_calls(policy.backbone)
    expert_calls, h2 = count_calls(policy.action_expert)
    policy.predict_action_chunk(obs_of(synthetic_batch(policy.config, 1, generator=generator)))
    h1.remove(), h2.remove()
    assert len(backbone_calls) == 1 and len(expert_calls) == policy.config.flow_steps


def test_predictions_are_deterministic_given_the_noise(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer).eval()
    obs = obs_of(synthetic_batch(policy.config, 2, generator=generator))
    noise = torch.randn(2, 6, 7, generator=generator)
    a1, w1 = policy.predict_action_chunk(obs, noise=noise)
    a2, w2 = policy.predict_action_chunk(obs, noise=noise)
    assert torch.equal(a1, a2) and torch.equal(w1, w2)


def test_flow_samples_draw_k_targets_from_one_backbone_pass(normalizer, generator):
    batch = synthetic_batch(make("router_wrist_prompt", normalizer).config, 3, generator=generator)
    one, four = (make("router_wrist_prompt", normalizer, flow_samples=k) for k in (1, 4))
    four.load_state_dict(one.state_dict())
    rows = []
    backbone_calls, h1 = count_calls(four.backbone)
    h2 = four.action_expert.register_forward_hook(lambda _m, args, _o: rows.append(len(args[0])))
    torch.manual_seed(5)
    loss4, _ = four.compute_loss(batch)
    h1.remove(), h2.remove()
    assert len(backbone_calls) == 1 and rows == [12]
    # The same draws as one pass per repeated row: the loss of a batch whose rows appear k times.
    repeated = {
        key: value.repeat_interleave(4, 0) if torch.is_tensor(value) else
        [item for item in value for _ in range(4)]
        for key, value in batch.items()
    }  # fmt: skip
    torch.manual_seed(5)
    loss1, _ = one.compute_loss(repeated)
    assert torch.allclose(loss1, loss4, atol=1e-6)
    loss4.backward()
    assert all(p.grad is not None for p in four.trainable_parameters() if p.requires_grad)


def test_noise_temperature_scales_the_drawn_noise(normalizer, generator):
    obs = obs_of(
        synthetic_batch(make("router_wrist_prompt", normalizer).config, 2, generator=generator)
    )
    cold = make("router_wrist_prompt", normalizer, noise_temperature=0.0).eval()
    chunks = [cold.predict_action_chunk(obs)[0] for _ in range(2)]
    assert torch.equal(chunks[0], chunks[1])  # deterministic: the flow starts at zero
    assert torch.equal(chunks[0], cold.predict_action_chunk(obs, noise=torch.zeros(2, 6, 7))[0])
    half = make("router_wrist_prompt", normalizer, noise_temperature=0.5).eval()
    torch.manual_seed(3)
    drawn = half.predict_action_chunk(obs)[0]
    torch.manual_seed(3)
    scaled = half.predict_action_chunk(obs, noise=0.5 * torch.randn(2, 6, 7))[0]
    assert torch.allclose(drawn, scaled)
    given = torch.randn(2, 6, 7, generator=generator)  # given noise is used as it is
    warm = make("router_wrist_prompt", normalizer).eval()
    assert torch.equal(
        half.predict_action_chunk(obs, noise=given)[0],
        warm.predict_action_chunk(obs, noise=given)[0],
    )


# ---- hard skipping -----------------------------------------------------------------------


def steer_router(policy, logits):
    """Make the router output fixed logits, whatever its input."""
    with torch.no_grad():
        policy.router.mlp[-1].weight.zero_()
        policy.router.mlp[-1].bias.copy_(torch.tensor(logits))


def test_hard_skipping_equals_the_soft_path_and_encodes_fewer_views(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer, skip_threshold=0.2).eval()
    steer_router(policy, [0.0, 2.5, -3.0])  # softmax ≈ [0.07, 0.92, 0.004]: two views skipped
    obs = obs_of(synthetic_batch(policy.config, 1, generator=generator))
    noise = torch.randn(1, 6, 7, generator=generator)
    calls, handle = count_calls(policy.image_encoder)
    hard, w_hard = policy.predict_action_chunk(obs, noise=noise, skip=True)
    n_hard = len(calls)
    soft, w_soft = policy.predict_action_chunk(obs, noise=noise, skip=False)
    handle.remove()
    assert w_hard[0, 0] == 0 and w_hard[0, 2] == 0 and w_hard[0, 1] > 0.9
    assert torch.equal(w_hard, w_soft)
    torch.testing.assert_close(hard, soft, rtol=0, atol=1e-6)
    assert n_hard == 2 and len(calls) - n_hard == 4  # wrist + thermal vs. all four views


def test_skipping_is_per_sample_within_a_batch(normalizer, generator):
    policy = make("channel_concat", normalizer).eval()
    batch = obs_of(synthetic_batch(policy.config, 3, generator=generator))
    batch[image_mask_key("thermal")] = torch.tensor([True, False, True])
    batch[image_mask_key("tactile")] = torch.tensor([False, False, False])
    noise = torch.randn(3, 6, 7, generator=generator)
    rows = []
    handle = policy.image_encoder.register_forward_hook(
        lambda _m, args, _o: rows.append(len(args[0]))
    )
    hard, _ = policy.predict_action_chunk(batch, noise=noise)
    handle.remove()
    soft, _ = policy.predict_action_chunk(batch, noise=noise, skip=False)
    torch.testing.assert_close(hard, soft, rtol=0, atol=1e-5)
    assert sorted(rows) == [2, 3, 3]  # tactile never encoded, thermal for two samples


# ---- missing sensors ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["static_multimodal", "channel_concat", "router_wrist_prompt"])
def test_a_missing_view_is_ignored_whatever_its_pixels(name, normalizer, generator):
    policy = make(name, normalizer).eval()
    obs = obs_of(synthetic_batch(policy.config, 2, generator=generator, missing=("thermal",)))
    noise = torch.randn(2, 6, 7, generator=generator)
    a1, w1 = policy.predict_action_chunk(obs, noise=noise)
    obs[image_key("thermal")] = torch.full_like(obs[image_key("thermal")], 255)
    a2, _ = policy.predict_action_chunk(obs, noise=noise)
    torch.testing.assert_close(a1, a2, rtol=0, atol=1e-6)
    if w1 is not None:
        assert (w1[:, 1] == 0).all()
        torch.testing.assert_close(w1.sum(-1), torch.ones(2))


def test_a_missing_view_changes_the_prediction(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer).eval()
    batch = synthetic_batch(policy.config, 1, generator=generator)
    noise = torch.randn(1, 6, 7, generator=generator)
    a1, _ = policy.predict_action_chunk(obs_of(batch), noise=noise)
    batch[image_mask_key("external")] = torch.tensor([False])
    a2, _ = policy.predict_action_chunk(obs_of(batch), noise=noise)
    assert not torch.allclose(a1, a2)


# ---- bad input ---------------------------------------------------------------------------


def good_obs(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer)
    return policy, obs_of(synthetic_batch(policy.config, 2, generator=generator))


def test_a_missing_view_key_names_the_key(normalizer, generator):
    policy, obs = good_obs(normalizer, generator)
    del obs[image_key("thermal")]
    with pytest.raises(InvalidValueError, match=r"lacks 'observation\.images\.thermal'"):
        policy.predict_action_chunk(obs)


def test_a_wrong_image_size_names_the_key_and_the_expected_shape(normalizer, generator):
    policy, obs = good_obs(normalizer, generator)
    obs[image_key("wrist")] = torch.zeros(2, 48, 48, 3, dtype=torch.uint8)
    with pytest.raises(
        InvalidValueError, match=r"observation\.images\.wrist.*\[2, 32, 32, 3\].*\[2, 48, 48, 3\]"
    ):
        policy.predict_action_chunk(obs)


def test_float_images_are_rejected(normalizer, generator):
    policy, obs = good_obs(normalizer, generator)
    obs[image_key("wrist")] = obs[image_key("wrist")].float()
    with pytest.raises(InvalidValueError, match=r"observation\.images\.wrist.*uint8"):
        policy.predict_action_chunk(obs)


def test_a_nan_state_names_the_state(normalizer, generator):
    policy, obs = good_obs(normalizer, generator)
    obs[OBS_STATE][1, 3] = float("nan")
    with pytest.raises(InvalidValueError, match=r"observation\.state.*NaN"):
        policy.predict_action_chunk(obs)


@pytest.mark.parametrize("prompt", [42, ["ok", 7], "two samples, one prompt", ["only one"]])
def test_a_prompt_of_the_wrong_type_or_count_names_the_task(prompt, normalizer, generator):
    policy, obs = good_obs(normalizer, generator)
    obs[TASK] = prompt
    with pytest.raises(InvalidValueError, match="'task'"):
        policy.predict_action_chunk(obs)


def test_a_single_prompt_string_is_fine_for_a_batch_of_one(normalizer, generator):
    policy = make("router_wrist_prompt", normalizer)
    obs = obs_of(synthetic_batch(policy.config, 1, generator=generator))
    obs[TASK] = "turn the valve"
    actions, _ = policy.predict_action_chunk(obs)
    assert actions.shape == (1, 6, 7)


def test_a_wrong_action_horizon_names_the_action(normalizer, generator):
    policy = make("rgb_only", normalizer)
    batch = synthetic_batch(policy.config, 2, generator=generator)
    batch[ACTION] = batch[ACTION][:, :3]
    with pytest.raises(InvalidValueError, match=r"'action'.*\[2, 6, 7\]"):
        policy.compute_loss(batch)


def test_partial_skipping_works_under_bfloat16_autocast(normalizer, generator):
    policy = make("channel_concat", normalizer).eval()
    batch = obs_of(synthetic_batch(policy.config, 2, generator=generator))
    batch[image_mask_key("thermal")] = torch.tensor([True, False])
    with torch.autocast("cpu", dtype=torch.bfloat16):
        actions, _ = policy.predict_action_chunk(batch)
    assert actions.dtype == torch.float32 and torch.isfinite(actions).all()
