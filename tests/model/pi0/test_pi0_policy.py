"""The routed pi0 as a policy: a batch of the data contract in, a loss or a chunk in raw units
out; a saved folder (weights, LoRA, normaliser, tokenizer) reloads into the same policy."""

import pytest
import torch
from tiny_inputs import CONFIG, ROUTING, make_batch, make_normalizer, save_tokenizer

from selvla.core.constants import ACTION, CAMERA_LABELS
from selvla.core.errors import InvalidValueError
from selvla.model.pi0 import Pi0Inputs, Pi0Policy, apply_pi0_lora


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
    with pytest.raises(InvalidValueError, match=r"noise: expected float\[2, 4, 10\]"):
        policy.predict_action_chunk(obs, torch.zeros(2, 4, 7))
