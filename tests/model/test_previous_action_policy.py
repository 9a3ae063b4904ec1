"""The observation-history lever: a `previous_action` policy reads the previous action into its
state token, names it when missing, and keeps it through a checkpoint; other policies ignore it."""

import pytest
import torch

from selvla.core.constants import ACTION, CAMERA_LABELS, OBS_PREVIOUS_ACTION
from selvla.core.errors import InvalidValueError
from selvla.model import Policy, policy_config
from selvla.model.profiling import synthetic_batch


def make(normalizer, **overrides):
    torch.manual_seed(0)
    config = policy_config("router_wrist_prompt", size="tiny", horizon=5, **overrides)
    return Policy(config, normalizer).eval()


def observation(policy, previous):
    batch = synthetic_batch(policy.config, 2, generator=torch.Generator().manual_seed(1))
    obs = {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}
    obs[OBS_PREVIOUS_ACTION] = torch.full((2, 7), float(previous))
    return obs


def predict(policy, obs):
    noise = torch.randn(2, 5, 7, generator=torch.Generator().manual_seed(3))
    return policy.predict_action_chunk(obs, noise=noise)[0]


def test_the_previous_action_changes_the_chunk(normalizer):
    policy = make(normalizer, previous_action=True)
    assert not torch.allclose(predict(policy, observation(policy, 0.0)),
                              predict(policy, observation(policy, 1.0)))  # fmt: skip


def test_a_policy_without_the_lever_ignores_it(normalizer):
    policy = make(normalizer)
    assert policy.previous_action_proj is None
    assert torch.equal(predict(policy, observation(policy, 0.0)),
                       predict(policy, observation(policy, 1.0)))  # fmt: skip


def test_a_missing_previous_action_is_named(normalizer):
    policy = make(normalizer, previous_action=True)
    obs = observation(policy, 0.0)
    del obs[OBS_PREVIOUS_ACTION]
    with pytest.raises(InvalidValueError, match=r"lacks 'observation\.previous_action'"):
        policy.predict_action_chunk(obs)
    obs[OBS_PREVIOUS_ACTION] = torch.full((2, 7), float("nan"))
    with pytest.raises(InvalidValueError, match="previous_action"):
        policy.predict_action_chunk(obs)


def test_the_lever_survives_a_checkpoint(normalizer, tmp_path):
    policy = make(normalizer, previous_action=True)
    policy.save_pretrained(tmp_path / "p")
    loaded = Policy.from_pretrained(tmp_path / "p").eval()
    assert loaded.config.previous_action
    obs = observation(policy, 0.5)
    assert torch.equal(predict(policy, obs), predict(loaded, obs))
