"""The routed pi0 as a policy: a batch of the data contract in, a loss or a chunk in raw units
out; a saved folder (weights, LoRA, normaliser, tokenizer) reloads into the same policy, and
`load_policy` opens it as the closed loop's `ConfiguredPolicy`."""

import json

import pytest
import torch
from tiny_inputs import CONFIG, ROUTING, make_batch, make_normalizer, save_tokenizer

from selvla.core.constants import ACTION, CAMERA_LABELS
from selvla.core.errors import InvalidValueError
from selvla.core.inference import ConfiguredPolicy
from selvla.model.pi0 import Pi0Inputs, Pi0Policy, apply_pi0_lora
from selvla.model.policy import load_policy


@pytest.fixture(scope="module")
def tiny_config():
    """The conftest's `random_routed` builds at this size: vectors wider than the robot's."""
    return CONFIG


@pytest.fixture
def policy(random_routed, tmp_path):
    model = random_routed(seed=5)
    apply_pi0_lora(model, rank=2, verbose=False)
    with torch.no_grad():
        for name, param in model.named_parameters():
            if "lora_B" in name:
                param.normal_(0, 0.1)
    inputs = Pi0Inputs(CONFIG, ROUTING, save_tokenizer(tmp_path / "tokenizer"), make_normalizer())
    return Pi0Policy(model, inputs).eval()


def test_a_saved_policy_reloads_into_the_same_policy(policy, tmp_path):
    batch = make_batch()
    batch[CAMERA_LABELS] = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
    obs = {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}
    noise = torch.randn(2, CONFIG.horizon, CONFIG.action_dim)
    actions, weights = policy.predict_action_chunk(obs, noise)
    assert actions.shape == (2, CONFIG.horizon, 7) and weights.shape == (2, 3)
    torch.manual_seed(0)
    loss, metrics = policy.compute_loss(batch)
    loaded = Pi0Policy.from_pretrained(policy.save_pretrained(tmp_path / "saved")).eval()
    assert loaded.model.lora == {"rank": 2, "alpha": 2}
    again, again_weights = loaded.predict_action_chunk(obs, noise)
    torch.testing.assert_close(again, actions)
    torch.testing.assert_close(again_weights, weights)
    torch.manual_seed(0)
    torch.testing.assert_close(loaded.compute_loss(batch)[0], loss)
    assert {"loss_action", "loss_routing", "router_accuracy"} <= set(metrics)


def test_actions_come_back_in_raw_units(policy):
    obs = {k: v for k, v in make_batch().items() if k != ACTION}
    noise = torch.randn(2, CONFIG.horizon, CONFIG.action_dim)
    actions, _ = policy.predict_action_chunk(obs, noise)
    model = policy.model
    with torch.no_grad():
        chunk = model.sample_actions(policy.inputs.observation(obs), noise)
    torch.testing.assert_close(actions, chunk[..., :7] * 4 - 1)


def test_a_policy_needs_action_statistics_and_noise_of_its_shape(policy, tmp_path):
    with pytest.raises(InvalidValueError, match="normaliser with action statistics"):
        Pi0Policy(policy.model, Pi0Inputs(CONFIG, ROUTING, policy.inputs.tokenizer))
    obs = {k: v for k, v in make_batch().items() if k != ACTION}
    with pytest.raises(
        InvalidValueError, match=r"noise: expected float\[2, 4, 10\] or float\[2, 4, 7\]"
    ):
        policy.predict_action_chunk(obs, torch.zeros(2, 4, 5))


def test_noise_of_the_robot_s_dims_starts_the_padded_dims_at_zero(policy):
    obs = {k: v for k, v in make_batch().items() if k != ACTION}
    noise = torch.randn(2, CONFIG.horizon, 7)
    actions, _ = policy.predict_action_chunk(obs, noise)
    padded = torch.nn.functional.pad(noise, (0, CONFIG.action_dim - 7))
    torch.testing.assert_close(actions, policy.predict_action_chunk(obs, padded)[0])


def test_load_policy_opens_a_pi0_folder_as_a_configured_policy(policy, tmp_path):
    from selvla.model import policy as selvla_policy
    from selvla.model.pi0 import policy as pi0_policy

    assert selvla_policy.PI0_KEY == pi0_policy.PI0_KEY
    loaded = load_policy(policy.save_pretrained(tmp_path / "saved"))
    assert isinstance(loaded, Pi0Policy) and not loaded.training
    assert isinstance(loaded, ConfiguredPolicy)
    config = loaded.config
    assert config.views == ROUTING.views and config.routed_views == ROUTING.routed_views
    assert (config.anchor_view, config.horizon) == (ROUTING.anchor_view, CONFIG.horizon)
    assert (config.action_dim, config.state_dim) == (7, 7)  # the robot's, not pi0's padded 10
    assert not config.privileged and not config.previous_action
    saved = json.loads(json.dumps(config.to_dict()))
    assert saved["pi0"]["action_dim"] == 10 and saved["routing"]["views"] == list(ROUTING.views)
