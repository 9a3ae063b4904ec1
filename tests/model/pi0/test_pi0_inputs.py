"""From the data contract's batches to pi0's inputs, as LeRobot 0.6's pi0 preprocesses them.

Reference: image = 2·bilinear(uint8 / 255 → S×S, aspect kept, black padding) − 1, channels
first, an absent camera all −1; prompt = tokenizer(task + "\\n", 48 ids, right-padded);
state, actions = zero-padded normalised vectors. The tokenizer is a tiny one built with the
`tokenizers` library (`tiny_inputs`; PaliGemma's is out of reach).
"""

import dataclasses

import pytest
import torch
import torch.nn.functional as F
from tiny_inputs import (
    BATCH,
    BOS,
    CONFIG,
    NEWLINE,
    PAD,
    ROBOT_DIMS,
    ROUTING,
    SIDE,
    make_batch,
    make_normalizer,
    save_tokenizer,
)

from selvla.core.constants import (
    ACTION,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    OBS_STATE,
    TASK,
    VIEWS,
    image_key,
    image_mask_key,
)
from selvla.core.errors import InvalidValueError
from selvla.model.pi0 import (
    Pi0Inputs,
    Pi0RoutingConfig,
    RoutedPi0Model,
    load_tokenizer,
    routed_pi0_loss,
)


@pytest.fixture(scope="module")
def tokenizer_folder(tmp_path_factory):
    return save_tokenizer(tmp_path_factory.mktemp("tokenizer") / "tiny")


@pytest.fixture
def inputs(tokenizer_folder):
    return Pi0Inputs(CONFIG, ROUTING, tokenizer_folder, make_normalizer())


def test_images_are_resized_to_pi0s_side_and_scaled_to_minus_one_one(inputs):
    batch = make_batch()
    obs = inputs.observation(batch)
    size = CONFIG.image_size
    assert obs.images.shape == (BATCH, len(VIEWS), 3, size, size)
    for index, view in enumerate(VIEWS):
        pixels = batch[image_key(view)].permute(0, 3, 1, 2).float() / 255
        expected = F.interpolate(pixels, size=(size, size), mode="bilinear", align_corners=False)
        torch.testing.assert_close(obs.images[:, index], expected.clamp(0, 1) * 2 - 1)
    assert bool(obs.image_masks.all())


def test_channels_come_first_in_rgb_order(inputs):
    batch = make_batch()
    red = torch.zeros(BATCH, SIDE, SIDE, 3, dtype=torch.uint8)
    red[..., 0] = 255
    batch[image_key("wrist")] = red
    wrist = inputs.observation(batch).images[:, 0]
    torch.testing.assert_close(wrist[:, 0], torch.ones_like(wrist[:, 0]))
    torch.testing.assert_close(wrist[:, 1:], -torch.ones_like(wrist[:, 1:]))


def test_a_wide_image_keeps_its_aspect_ratio_with_black_bands(inputs):
    obs = inputs.observation(make_batch(side=SIDE // 2, width=SIDE))  # 32 × 64 → 14 × 28
    size = CONFIG.image_size
    band = (size - size // 2) // 2
    images = obs.images[:, 0]
    assert bool((images[..., :band, :] == -1).all()) and bool((images[..., -band:, :] == -1).all())
    assert not bool((images[..., band:-band, :] == -1).all())


def test_an_absent_camera_is_all_minus_one_and_masked(inputs):
    batch = make_batch()
    batch[image_mask_key("thermal")] = torch.tensor([True, False])
    obs = inputs.observation(batch)
    assert obs.image_masks.tolist() == [[True] * 4, [True, True, False, True]]
    assert bool((obs.images[1, 2] == -1).all()) and not bool((obs.images[0, 2] == -1).all())


def test_the_prompt_gets_a_newline_and_is_right_padded_to_48_tokens(inputs):
    obs = inputs.observation(make_batch())
    assert obs.tokens.shape == obs.token_mask.shape == (BATCH, 48)
    first = [BOS, 5, 6, 7, 8, NEWLINE]
    second = [BOS, 5, 9, NEWLINE]  # already ended with a newline: not doubled
    assert obs.tokens[0, :6].tolist() == first and obs.tokens[1, :4].tolist() == second
    assert obs.token_mask.sum(1).tolist() == [6, 4]
    assert bool((obs.tokens[1, 4:] == PAD).all()) and not bool(obs.token_mask[1, 4:].any())


def test_state_and_actions_are_normalised_and_zero_padded(inputs):
    batch = make_batch()
    batch[ACTION_IS_PAD] = torch.zeros(BATCH, CONFIG.horizon, dtype=torch.bool)
    training = inputs.training_batch(batch)
    state, actions = training.observation.state, training.actions
    assert state.shape == (BATCH, CONFIG.state_dim) and actions.shape[-1] == CONFIG.action_dim
    torch.testing.assert_close(state[:, :ROBOT_DIMS], (batch[OBS_STATE] - 0.5) / 2)
    torch.testing.assert_close(actions[..., :ROBOT_DIMS], (batch[ACTION] + 1) / 4)
    assert bool((state[:, ROBOT_DIMS:] == 0).all()) and bool((actions[..., ROBOT_DIMS:] == 0).all())
    assert training.action_dim == ROBOT_DIMS and training.action_is_pad is not None
    decoded = inputs.decode_actions(actions, training.action_dim)
    torch.testing.assert_close(decoded, batch[ACTION])


def test_camera_labels_follow_the_routings_views(tokenizer_folder):
    routing = Pi0RoutingConfig(views=("wrist", "thermal", "tactile"), router_hidden=16)
    inputs = Pi0Inputs(CONFIG, routing, tokenizer_folder)
    batch = {k: v for k, v in make_batch().items() if k != image_key("external")}
    batch[CAMERA_LABELS] = torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # external, thermal, …
    training = inputs.training_batch(batch)
    assert training.camera_labels is not None
    assert training.camera_labels.tolist() == [[0.0, 1.0], [1.0, 0.0]]
    assert training.observation.images.shape[1] == 3


def test_the_batch_trains_the_routed_pi0(inputs):
    model = RoutedPi0Model(CONFIG, ROUTING)
    batch = make_batch()
    batch[CAMERA_LABELS] = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
    loss, metrics = routed_pi0_loss(model, inputs.training_batch(batch))
    loss.backward()
    assert torch.isfinite(loss) and "loss_routing" in metrics
    assert model.router.mlp[-1].weight.grad is not None


def test_bad_tokenizer_folders_are_named(tmp_path):
    with pytest.raises(InvalidValueError, match=r"is not a folder.*nothing is fetched"):
        load_tokenizer(tmp_path / "missing")
    with pytest.raises(InvalidValueError, match="cannot be read"):
        load_tokenizer(tmp_path)  # an empty folder
    no_pad = save_tokenizer(tmp_path / "no_config", config=False)
    with pytest.raises(InvalidValueError, match="has no pad token"):
        load_tokenizer(no_pad)


def test_token_ids_past_the_text_embedding_are_refused(tokenizer_folder):
    small = dataclasses.replace(CONFIG, vocab_size=9)  # "up" is id 9
    inputs = Pi0Inputs(small, ROUTING, tokenizer_folder)
    with pytest.raises(InvalidValueError, match="token id 9, past the model's text embedding of 9"):
        inputs.observation(make_batch())


def test_mismatched_dims_are_named(inputs):
    batch = make_batch()
    batch[OBS_STATE] = torch.zeros(BATCH, 11)
    with pytest.raises(
        InvalidValueError, match=r"'observation\.state' has 11 dims, more than .* 10"
    ):
        inputs.observation(batch)
    batch[OBS_STATE] = torch.zeros(BATCH, 6)
    with pytest.raises(InvalidValueError, match=r"has 6 dims, the normaliser's statistics \[7\]"):
        inputs.observation(batch)
    batch = make_batch()
    batch[ACTION] = torch.zeros(BATCH, CONFIG.horizon + 1, ROBOT_DIMS)
    with pytest.raises(InvalidValueError, match=r"'action': expected float32\[2, 4, A\]"):
        inputs.training_batch(batch)
    batch = make_batch()
    batch[image_key("tactile")] = batch[image_key("tactile")].float()
    with pytest.raises(
        InvalidValueError, match=r"tactile': expected uint8\[2, H, W, 3\], got float"
    ):
        inputs.observation(batch)
    del batch[image_key("tactile")]
    with pytest.raises(InvalidValueError, match=r"lacks 'observation\.images\.tactile'"):
        inputs.observation(batch)
    batch = make_batch()
    del batch[TASK]
    with pytest.raises(InvalidValueError, match="lacks 'task'"):
        inputs.observation(batch)
    batch[TASK] = ["one prompt"]
    with pytest.raises(InvalidValueError, match="1 prompts for 2 states"):
        inputs.observation(batch)
