"""The library's pi0 against `pi0_reference`, a plain-torch second derivation of LeRobot's.

The reference reads the tensors by their LeRobot names from the file the library saved, so this
also pins what each name means. Equality to LeRobot's own numbers needs LeRobot and its
checkpoint, which these tests may not download.
"""

import dataclasses

import pi0_reference
import pytest
import torch
from safetensors.torch import load_file

from selvla.model.pi0 import LEROBOT, load_pi0, save_pi0


@pytest.fixture
def lerobot_state_dict(tiny_model, tmp_path):
    path = tmp_path / "model.safetensors"
    save_pi0(tiny_model, path, LEROBOT)
    return {k.removeprefix("model."): v for k, v in load_file(path).items()}, path


@pytest.fixture
def masked_observation(make_observation):
    """An absent second camera in sample 0 and two padded prompt tokens in sample 1."""
    obs = make_observation()
    image_masks, token_mask = obs.image_masks.clone(), obs.token_mask.clone()
    image_masks[0, 1] = False
    token_mask[1, -2:] = False
    return dataclasses.replace(obs, image_masks=image_masks, token_mask=token_mask)


@torch.no_grad()
def test_velocities_match_the_reference(tiny_config, lerobot_state_dict, masked_observation, noise):
    state_dict, path = lerobot_state_dict
    model = load_pi0(path, horizon=tiny_config.horizon, vision_heads=tiny_config.vision_heads)
    t = torch.tensor([0.9, 0.35])
    expected = pi0_reference.velocity(state_dict, tiny_config, masked_observation, noise, t)
    torch.testing.assert_close(model.eval()(masked_observation, noise, t), expected)


def test_sampled_chunks_match_the_reference(
    tiny_model, tiny_config, lerobot_state_dict, masked_observation, noise
):
    state_dict, _ = lerobot_state_dict
    with torch.no_grad():
        expected = pi0_reference.sample(state_dict, tiny_config, masked_observation, noise)
    torch.testing.assert_close(tiny_model.sample_actions(masked_observation, noise), expected)
