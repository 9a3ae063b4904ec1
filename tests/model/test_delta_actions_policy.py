"""The delta-action lever: the policy generates joint targets relative to the state it reads,
normalised with `action.delta`, and returns absolute targets; it refuses a normaliser without
those statistics and keeps the lever through a checkpoint."""

import pytest
import torch
from torch import nn

from selvla.core.constants import ACTION, CAMERA_LABELS, OBS_STATE
from selvla.core.delta_actions import DELTA_ACTION
from selvla.core.errors import InvalidValueError
from selvla.data.normalizer import Normalizer
from selvla.model import Policy, policy_config
from selvla.model.profiling import synthetic_batch


class StandStill(nn.Module):
    """An action expert whose velocity is 0: the sampled chunk is the (normalised) noise."""

    def forward(self, x, *args):
        return torch.zeros_like(x)


def make(normalizer, **overrides):
    torch.manual_seed(0)
    config = policy_config("router_wrist_prompt", size="tiny", horizon=5, **overrides)
    return Policy(config, normalizer).eval()


def observation(policy):
    batch = synthetic_batch(policy.config, 2, generator=torch.Generator().manual_seed(1))
    return {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}


def test_the_chunk_is_the_state_plus_the_generated_offsets(normalizer):
    policy = make(normalizer, delta_actions=True)
    policy.action_expert = StandStill()
    obs = observation(policy)
    noise = torch.randn(2, 5, 7, generator=torch.Generator().manual_seed(3))
    chunk, _ = policy.predict_action_chunk(obs, noise=noise)
    offsets = normalizer.unnormalize(DELTA_ACTION, noise)
    state = obs[OBS_STATE]
    assert torch.allclose(chunk[..., :6], state[:, None, :6] + offsets[..., :6], atol=1e-6)
    assert torch.allclose(chunk[..., 6], offsets[..., 6], atol=1e-6)
    absolute = make(normalizer)
    absolute.action_expert = StandStill()
    expected = normalizer.unnormalize(ACTION, noise)
    assert torch.allclose(absolute.predict_action_chunk(obs, noise=noise)[0], expected)


def test_training_targets_are_the_normalised_offsets(normalizer, monkeypatch):
    policy = make(normalizer, delta_actions=True, flow_samples=1)
    batch = synthetic_batch(policy.config, 2, generator=torch.Generator().manual_seed(1))
    seen = {}

    def interpolate(actions, noise, t):
        seen["actions"] = actions
        return noise, noise - actions

    monkeypatch.setattr("selvla.model.policy.interpolate", interpolate)
    policy.compute_loss(batch)
    offsets = batch[ACTION] - torch.cat([batch[OBS_STATE][:, :6], torch.zeros(2, 1)], 1)[:, None]
    assert torch.allclose(seen["actions"], normalizer.normalize(DELTA_ACTION, offsets), atol=1e-6)


def test_a_normaliser_without_delta_statistics_is_refused(normalizer):
    stats = {key: {"mean": [0.0] * 7, "std": [1.0] * 7, "q01": [-1.0] * 7, "q99": [1.0] * 7}
             for key in (OBS_STATE, ACTION)}  # fmt: skip
    plain = Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "quantile"})
    with pytest.raises(InvalidValueError, match=r"'action\.delta' statistics"):
        make(plain, delta_actions=True)


def test_the_lever_survives_a_checkpoint(normalizer, tmp_path):
    policy = make(normalizer, delta_actions=True)
    policy.save_pretrained(tmp_path / "p")
    loaded = Policy.from_pretrained(tmp_path / "p").eval()
    assert loaded.config.delta_actions
    obs = observation(policy)
    noise = torch.randn(2, 5, 7, generator=torch.Generator().manual_seed(3))
    assert torch.equal(policy.predict_action_chunk(obs, noise=noise)[0],
                       loaded.predict_action_chunk(obs, noise=noise)[0])  # fmt: skip
