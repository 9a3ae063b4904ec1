"""The skill ceilings: `privileged` (rgb_only plus the hidden variable in the state token) and
`privileged_router` (the paper's router plus it). They really read it, other policies ignore
it, a missing one is named, checkpoints keep it."""

import dataclasses
import json

import pytest
import torch

from selvla.core.constants import ACTION, CAMERA_LABELS, OBS_PRIVILEGED
from selvla.core.errors import InvalidValueError
from selvla.model import POLICY_PRESETS, Policy, policy_config
from selvla.model.profiling import synthetic_batch


def make(name, normalizer):
    torch.manual_seed(0)
    return Policy(policy_config(name, size="tiny", horizon=5), normalizer).eval()


def obs_with(config, generator, hidden):
    batch = synthetic_batch(config, 2, generator=generator)
    obs = {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS, OBS_PRIVILEGED)}
    if hidden is not None:
        obs[OBS_PRIVILEGED] = torch.full((2, 1), float(hidden))
    return obs


def predict(policy, obs):
    noise = torch.randn(2, policy.config.horizon, policy.config.action_dim,
                        generator=torch.Generator().manual_seed(3))  # fmt: skip
    return policy.predict_action_chunk(obs, noise=noise)[0]


CEILINGS = {"privileged": "rgb_only", "privileged_router": "router_wrist_prompt"}
"""Each ceiling and the policy whose inputs it has, besides the hidden variable."""


@pytest.mark.parametrize(("ceiling", "policy"), CEILINGS.items())
def test_a_ceiling_is_its_policy_plus_the_hidden_variable(ceiling, policy):
    privileged, plain = POLICY_PRESETS[ceiling], POLICY_PRESETS[policy]
    assert privileged.privileged and not plain.privileged
    assert dataclasses.replace(privileged, name=policy, privileged=False) == plain
    assert not any(c.privileged for n, c in POLICY_PRESETS.items() if n not in CEILINGS)


def test_its_other_weights_start_as_rgb_only_and_the_token_count_is_the_same(normalizer):
    privileged, rgb = make("privileged", normalizer), make("rgb_only", normalizer)
    ours, theirs = privileged.state_dict(), rgb.state_dict()
    assert set(ours) - set(theirs) == {"privileged_proj.weight"}
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)
    assert privileged.num_prefix_tokens == rgb.num_prefix_tokens


@pytest.mark.parametrize("ceiling", CEILINGS)
def test_flipping_only_the_hidden_variable_changes_the_prediction(ceiling, normalizer, generator):
    policy = make(ceiling, normalizer)
    obs = obs_with(policy.config, generator, hidden=0)
    flipped = {**obs, OBS_PRIVILEGED: torch.ones(2, 1)}
    assert not torch.allclose(predict(policy, obs), predict(policy, flipped))
    assert torch.equal(predict(policy, obs), predict(policy, dict(obs)))  # deterministic


@pytest.mark.parametrize("ceiling", CEILINGS)
def test_it_gets_gradient_from_the_action_loss(ceiling, normalizer, generator):
    policy = make(ceiling, normalizer).train()
    batch = synthetic_batch(policy.config, 4, generator=generator)
    batch[OBS_PRIVILEGED] = torch.tensor([[0.0], [1.0], [1.0], [0.0]])
    loss, _ = policy.compute_loss(batch)
    loss.backward()
    assert policy.privileged_proj.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("name", ["rgb_only", "router_wrist_state"])
def test_other_policies_ignore_it(name, normalizer, generator):
    policy = make(name, normalizer)
    assert policy.privileged_proj is None
    obs = obs_with(policy.config, generator, hidden=None)
    without = predict(policy, obs)
    for hidden in (0, 1):
        assert torch.equal(predict(policy, {**obs, OBS_PRIVILEGED: torch.full((2, 1), hidden)}),
                           without)  # fmt: skip


def test_a_missing_hidden_variable_is_named(normalizer, generator):
    policy = make("privileged", normalizer)
    obs = obs_with(policy.config, generator, hidden=None)
    missing = r"lacks 'observation\.privileged' \(float32\[B, 1\], the task's hidden variable\)"
    with pytest.raises(InvalidValueError, match=missing):
        policy.predict_action_chunk(obs)
    batch = synthetic_batch(policy.config, 2, generator=generator)
    del batch[OBS_PRIVILEGED]  # synthetic batches carry it for a privileged policy
    with pytest.raises(InvalidValueError, match=missing):
        policy.compute_loss(batch)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (torch.ones(2), r"expected float32\[2, 1\], got float32\[2\]"),
        (torch.ones(3, 1), r"expected float32\[2, 1\], got float32\[3, 1\]"),
        (torch.full((2, 1), 0.5), "expected values 0 or 1"),
        ([[1.0], [0.0]], "expected a tensor, got list"),
    ],
)
def test_a_bad_hidden_variable_is_named(value, message, normalizer, generator):
    policy = make("privileged", normalizer)
    obs = {**obs_with(policy.config, generator, hidden=None), OBS_PRIVILEGED: value}
    with pytest.raises(InvalidValueError, match=message):
        policy.predict_action_chunk(obs)


def test_save_then_load_keeps_the_privileged_input(normalizer, generator, tmp_path):
    policy = make("privileged", normalizer)
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = Policy.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.config == policy.config and loaded.config.privileged
    meta = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert meta["policy"]["privileged"] is True
    for hidden in (0, 1):
        obs = obs_with(policy.config, generator, hidden=hidden)
        assert torch.equal(predict(policy, obs), predict(loaded, obs))


def test_a_checkpoint_written_before_the_field_loads_as_not_privileged(normalizer, tmp_path):
    make("rgb_only", normalizer).save_pretrained(tmp_path)
    meta = json.loads((tmp_path / "config.json").read_text())
    del meta["policy"]["privileged"]
    (tmp_path / "config.json").write_text(json.dumps(meta))
    assert not Policy.from_pretrained(tmp_path).config.privileged


def test_privileged_must_be_a_bool():
    with pytest.raises(InvalidValueError, match="privileged=1 must be True or False"):
        policy_config("rgb_only", privileged=1)
