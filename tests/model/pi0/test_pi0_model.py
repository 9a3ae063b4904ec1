"""pi0's attention invariants, its per-step velocities and its sampler, on a tiny random model.

Each invariant is pinned by changing one input and checking what must (and must not) move.
"""

import dataclasses

import pytest
import torch

from selvla.core.errors import InvalidValueError


def joint(model, obs, x_t, t):
    """(prefix out [B, P, D], suffix out [B, 1 + H, W]) of one joint pass."""
    prefix, valid = model.embed_prefix(obs)
    return model.hidden_states(prefix, valid, model.embed_suffix(obs.state, x_t, t))


def differs(a, b):
    return (a - b).abs().max().item() > 1e-3


@torch.no_grad()
def test_actions_reach_neither_the_prefix_nor_the_state(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    other = noise.clone()
    other[:, -1] += 1.0  # the last action token only
    prefix_a, suffix_a = joint(tiny_model, obs, noise, t)
    prefix_b, suffix_b = joint(tiny_model, obs, other, t)
    assert torch.equal(prefix_a, prefix_b)
    assert torch.equal(suffix_a[:, 0], suffix_b[:, 0])
    assert differs(suffix_a[:, 1], suffix_b[:, 1])  # action tokens see each other


@torch.no_grad()
def test_the_state_reaches_the_actions_but_not_the_prefix(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    moved = dataclasses.replace(obs, state=obs.state + 1.0)
    prefix_a, suffix_a = joint(tiny_model, obs, noise, t)
    prefix_b, suffix_b = joint(tiny_model, moved, noise, t)
    assert torch.equal(prefix_a, prefix_b)
    assert differs(suffix_a[:, 1:], suffix_b[:, 1:])


@torch.no_grad()
def test_the_prefix_is_bidirectional_and_the_state_sees_it(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    tokens = obs.tokens.clone()
    tokens[:, -1] = (tokens[:, -1] + 1) % tiny_model.config.vocab_size  # the last prompt token
    prefix_a, suffix_a = joint(tiny_model, obs, noise, t)
    prefix_b, suffix_b = joint(tiny_model, dataclasses.replace(obs, tokens=tokens), noise, t)
    assert differs(prefix_a[:, 0], prefix_b[:, 0])  # the first image token sees the prompt
    assert differs(suffix_a[:, 0], suffix_b[:, 0])


@torch.no_grad()
def test_a_padded_prompt_token_changes_nothing(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    short = dataclasses.replace(obs, tokens=obs.tokens[:, :3], token_mask=obs.token_mask[:, :3])
    mask = obs.token_mask.clone()
    mask[:, 3:] = False
    padded = dataclasses.replace(obs, token_mask=mask)
    tokens = obs.tokens.clone()
    tokens[:, 3:] = (tokens[:, 3:] + 7) % tiny_model.config.vocab_size
    repadded = dataclasses.replace(padded, tokens=tokens)
    v_padded = tiny_model(padded, noise, t)
    assert torch.equal(v_padded, tiny_model(repadded, noise, t))  # its value is never read
    # and it takes no position: the suffix sits where it would after the unpadded prompt
    torch.testing.assert_close(v_padded, tiny_model(short, noise, t))


@torch.no_grad()
def test_an_absent_cameras_pixels_change_nothing(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    masks = obs.image_masks.clone()
    masks[:, 1] = False
    absent = dataclasses.replace(obs, image_masks=masks)
    images = obs.images.clone()
    images[:, 1] = -1.0
    blank = dataclasses.replace(absent, images=images)
    assert torch.equal(tiny_model(absent, noise, t), tiny_model(blank, noise, t))
    assert differs(tiny_model(absent, noise, t), tiny_model(obs, noise, t))


@torch.no_grad()
def test_the_cached_step_equals_the_joint_pass(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    prefix, valid = tiny_model.embed_prefix(obs)
    cache = tiny_model.prefix_cache(prefix, valid)
    torch.testing.assert_close(
        tiny_model.cached_velocity(cache, valid, obs.state, noise, t), tiny_model(obs, noise, t)
    )


@torch.no_grad()
def test_velocities_depend_on_the_noise_and_the_time(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    v = tiny_model(obs, noise, t)
    assert v.shape == noise.shape
    assert differs(v, tiny_model(obs, noise + 0.5, t))
    assert differs(v, tiny_model(obs, noise, t - 0.1))


def test_the_sampler_takes_ten_euler_steps_from_one_to_zero(
    tiny_model, make_observation, noise, monkeypatch
):
    obs = make_observation()
    steps = []
    cached_velocity = tiny_model.cached_velocity

    def recorded(cache, valid, state, x_t, t):
        v = cached_velocity(cache, valid, state, x_t, t)
        steps.append((t.clone(), v))
        return v

    monkeypatch.setattr(tiny_model, "cached_velocity", recorded)
    actions = tiny_model.sample_actions(obs, noise)
    times = [t[0].item() for t, _ in steps]
    assert times == pytest.approx([1.0 - i / 10 for i in range(10)])
    expected = noise - 0.1 * sum(v for _, v in steps)
    torch.testing.assert_close(actions, expected)


def test_a_zero_velocity_returns_the_noise(fresh_model, make_observation, noise):
    model = fresh_model
    with torch.no_grad():
        model.action_out_proj.weight.zero_()
        model.action_out_proj.bias.zero_()
    assert torch.equal(model.sample_actions(make_observation(), noise), noise)


@torch.no_grad()
def test_the_loss_regresses_noise_minus_actions(tiny_model, make_observation, noise):
    obs, t = make_observation(), torch.tensor([0.7, 0.2])
    actions = torch.randn(noise.shape, generator=torch.Generator().manual_seed(3))
    x_t = t[:, None, None] * noise + (1 - t[:, None, None]) * actions
    expected = (tiny_model(obs, x_t, t) - (noise - actions)).square()
    torch.testing.assert_close(tiny_model.compute_loss(obs, actions, noise, t), expected)


def test_a_wrong_input_shape_is_named(tiny_model, make_observation, noise):
    obs = make_observation()
    small = dataclasses.replace(obs, images=obs.images[..., :14, :14])
    with pytest.raises(InvalidValueError, match=r"images: expected float\[2, 2, 3, 28, 28\]"):
        tiny_model.sample_actions(small, noise)
    with pytest.raises(InvalidValueError, match=r"noisy actions: expected float\[B, 4, 7\]"):
        tiny_model.sample_actions(obs, noise[:, :2])


@torch.no_grad()
def test_a_bfloat16_model_keeps_the_time_and_the_integration_in_float32(
    fresh_model, make_observation, noise
):
    model = fresh_model.to(torch.bfloat16)
    obs = make_observation()
    state, x_t = obs.state, noise
    # 0.9 and its bf16 rounding 0.8984375 are different times: so are their suffixes.
    near = torch.tensor([0.9, 0.9]), torch.tensor([0.8984375, 0.8984375])
    assert differs(*(model.embed_suffix(state, x_t, t).float() for t in near))
    assert model.sample_actions(obs, noise).dtype == torch.float32
