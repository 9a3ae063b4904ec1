"""The image encoder's token grid (the default 4x4 at 64 px, the finer 8x8 option) and its
spatial-softmax keypoint token."""

import pytest
import torch

from selvla.core.constants import ACTION, CAMERA_LABELS
from selvla.core.errors import InvalidValueError
from selvla.model import SIZES, Policy, PolicyConfig, policy_config
from selvla.model.image_encoder import ImageEncoder
from selvla.model.profiling import count_chunk_flops, meta_batch, meta_policy, synthetic_batch
from selvla.model.spatial_softmax import SpatialSoftmax


def obs_of(batch):
    return {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}


@pytest.mark.parametrize(("grid", "tokens"), [(0, 16), (4, 16), (8, 64), (16, 256)])
def test_a_64px_view_gives_the_grid_of_tokens(grid, tokens, generator):
    config = policy_config("router_wrist_prompt", token_grid=grid)
    assert config.dims.tokens_per_view == tokens
    encoder = ImageEncoder(config.dims, config.views)
    pixels = torch.randint(0, 256, (2, 64, 64, 3), dtype=torch.uint8, generator=generator)
    assert encoder(pixels, "wrist").shape == (2, tokens, SIZES["cpu"].width)


def test_the_default_grid_is_the_sizes_own():
    assert PolicyConfig().dims is SIZES["cpu"]
    assert policy_config("rgb_only", token_grid=4).dims is SIZES["cpu"]


@pytest.mark.parametrize("grid", [3, 32, 8.0])
def test_a_grid_the_stem_cannot_make_is_rejected(grid):
    with pytest.raises(InvalidValueError, match="token_grid"):
        policy_config("rgb_only", token_grid=grid)


def test_a_vit_keeps_its_own_grid():
    assert policy_config("rgb_only", size="pi0", token_grid=16).dims is SIZES["pi0"]
    with pytest.raises(InvalidValueError, match="patch_size"):
        policy_config("rgb_only", size="pi0", token_grid=8)


@pytest.mark.parametrize(
    ("name", "overrides", "tokens"),
    [
        ("rgb_only", {"token_grid": 4}, 16),  # the tiny size's own grid is 2x2
        ("static_multimodal", {"token_grid": 4}, 16),
        ("router_wrist_prompt", {"token_grid": 4}, 16),
        ("router_wrist_prompt", {"keypoints": 4}, 4 + 1),  # 2x2 and the keypoint token
    ],
)
def test_a_finer_encoder_trains_a_step_and_round_trips(
    name, overrides, tokens, normalizer, generator, tmp_path
):
    torch.manual_seed(0)
    config = policy_config(name, size="tiny", horizon=4, **overrides)
    policy = Policy(config, normalizer)
    views = len(config.views) if config.fusion == "sequence" else 1
    assert policy.num_prefix_tokens == views * tokens + config.dims.prompt_tokens + 1
    batch = synthetic_batch(config, 3, generator=generator)
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    loss, _ = policy.train().compute_loss(batch)
    loss.backward()
    if config.keypoints:  # the keypoints learn
        assert policy.image_encoder.keypoints.score.weight.grad.abs().sum() > 0
    optimizer.step()
    assert torch.isfinite(loss)
    assert torch.isfinite(policy.compute_loss(batch)[0])
    policy.save_pretrained(tmp_path)
    loaded = Policy.from_pretrained(tmp_path).eval()
    assert loaded.config == config
    noise = torch.randn(3, config.horizon, config.action_dim, generator=generator)
    a, _ = policy.eval().predict_action_chunk(obs_of(batch), noise=noise)
    b, _ = loaded.predict_action_chunk(obs_of(batch), noise=noise)
    assert torch.equal(a, b)


def test_profiling_counts_the_finer_grid(normalizer):
    flops = {}
    for grid in (2, 4):
        config = policy_config("router_wrist_prompt", size="tiny", horizon=4, token_grid=grid)
        real = count_chunk_flops(
            Policy(config, normalizer).eval(), obs_of(synthetic_batch(config, 1))
        )
        assert real == count_chunk_flops(meta_policy(config), obs_of(meta_batch(config)))
        flops[grid] = real
    for component in ("encoders", "router_gating", "backbone", "action_expert"):
        assert flops[4][component] > flops[2][component], component


def test_spatial_softmax_finds_a_hot_spot_between_cells():
    keypoints = SpatialSoftmax(channels=1, keypoints=1)
    with torch.no_grad():
        keypoints.score.weight.fill_(1.0)
        keypoints.score.bias.zero_()
        keypoints.log_temperature.fill_(-3.0)  # sharp: the mean sits on the hot cells
    features = torch.zeros(1, 1, 8, 8)
    features[0, 0, 2, 5] = features[0, 0, 2, 6] = 1.0  # row 2; between columns 5 and 6
    ((x, y),) = keypoints(features)[0].tolist()
    assert x == pytest.approx((5.5 + 0.5) / 4 - 1, abs=1e-3)  # cell centres at (i + 0.5) / 4 - 1
    assert y == pytest.approx((2 + 0.5) / 4 - 1, abs=1e-3)


def test_keypoints_add_one_token_per_view_that_moves_with_the_image(generator):
    config = policy_config("router_wrist_prompt", keypoints=8)
    assert config.dims.tokens_per_view == 17 and config.dims.keypoints == 8
    encoder = ImageEncoder(config.dims, config.views).eval()
    pixels = torch.zeros(2, 64, 64, 3, dtype=torch.uint8)
    pixels[0, 10:20, 10:20] = 255  # a bright square top left; in the other image bottom right
    pixels[1, 44:54, 44:54] = 255
    tokens = encoder(pixels, "wrist")
    assert tokens.shape == (2, 17, SIZES["cpu"].width)
    assert encoder.keypoints is not None
    _, middle = encoder.trunk.with_features(pixels.permute(0, 3, 1, 2).float() / 127.5 - 1)
    points = encoder.keypoints(middle)
    assert points.shape == (2, 8, 2) and points.abs().max() <= 1
    assert not torch.allclose(points[0], points[1])
    assert policy_config("router_wrist_prompt").dims.tokens_per_view == 16  # off by default


def test_keypoints_need_a_conv_stem():
    with pytest.raises(InvalidValueError, match=r"keypoints=4: .* vit encoder has none"):
        policy_config("rgb_only", size="pi0", keypoints=4)
    with pytest.raises(InvalidValueError, match="keypoints=-1"):
        policy_config("rgb_only", keypoints=-1)
