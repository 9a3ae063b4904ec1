"""Random-shift augmentation: an exact crop of the replicate-padded image, training mode only."""

import pytest
import torch
import torch.nn.functional as F

from selvla.core.constants import ACTION, CAMERA_LABELS, image_key
from selvla.core.errors import InvalidValueError
from selvla.model import Policy, PolicyConfig, policy_config
from selvla.model.augmentation import RandomShift
from selvla.model.profiling import synthetic_batch


def obs_of(batch):
    return {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}


def images(generator, dtype=torch.uint8, batch=8, size=16):
    pixels = torch.randint(0, 256, (batch, size, size, 3), generator=generator)
    return pixels.to(dtype)


def padded_crops(image, pad):
    """Every S×S window of `image` [S, S, 3] replicate-padded by `pad`, as [(2p+1)², S, S, 3]."""
    size = image.shape[0]
    padded = F.pad(image.permute(2, 0, 1)[None].float(), (pad,) * 4, mode="replicate")[0]
    windows = [
        padded[:, dy : dy + size, dx : dx + size].permute(1, 2, 0)
        for dy in range(2 * pad + 1)
        for dx in range(2 * pad + 1)
    ]
    return torch.stack(windows).to(image.dtype)


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
def test_shapes_and_dtype_are_kept(dtype, generator):
    x = images(generator, dtype)
    out = RandomShift(4)(x, generator=generator)
    assert out.shape == x.shape and out.dtype == dtype


def test_every_sample_is_a_crop_of_its_padded_image(generator):
    x = images(generator, batch=16)
    out = RandomShift(3)(x, generator=generator)
    for original, shifted in zip(x, out, strict=True):
        crops = padded_crops(original, 3)
        assert (crops == shifted).flatten(1).all(1).any()


def test_a_non_constant_image_moves_and_samples_move_differently(generator):
    x = images(generator, batch=16)
    out = RandomShift(4)(x, generator=generator)
    changed = (out != x).flatten(1).any(1)
    assert changed.sum() >= 14  # 1/81 of shifts are (0, 0)
    same = images(generator, batch=1).expand(16, -1, -1, -1)
    out = RandomShift(4)(same, generator=generator)
    assert len({tuple(o.flatten().tolist()) for o in out}) > 1


def test_a_row_shift_moves_rows_only(generator):
    x = images(generator, batch=16)
    out = RandomShift(3, col_pad=0)(x, generator=generator)
    index = torch.arange(x.shape[1])
    moved = 0
    for original, shifted in zip(x, out, strict=True):
        rows = [original[(index + dy).clamp(0, len(index) - 1)] for dy in range(-3, 4)]
        match = [dy for dy, r in zip(range(-3, 4), rows, strict=True) if torch.equal(r, shifted)]
        assert match, "not a crop of the image padded above and below"
        moved += match != [0]
    assert moved >= 10  # 1/7 of shifts are 0


def test_a_constant_image_and_pad_zero_are_left_as_they_are(generator):
    flat = torch.full((4, 16, 16, 3), 77, dtype=torch.uint8)
    assert torch.equal(RandomShift(4)(flat, generator=generator), flat)
    x = images(generator)
    assert RandomShift(0)(x) is x


def test_the_global_seed_makes_it_deterministic(generator):
    x = images(generator)
    torch.manual_seed(3)
    a = RandomShift(4)(x)
    torch.manual_seed(3)
    b = RandomShift(4)(x)
    assert torch.equal(a, b)


def encoder_inputs(policy):
    seen = {}
    handle = policy.image_encoder.register_forward_hook(
        lambda _m, args, _out: seen.__setitem__(args[1], args[0].clone())
    )
    return seen, handle


@pytest.mark.parametrize("name", ["rgb_only", "router_wrist_prompt"])
def test_training_shifts_every_view_independently(name, normalizer, generator):
    torch.manual_seed(0)
    policy = Policy(policy_config(name, size="tiny", horizon=4, random_shift=4), normalizer)
    batch = synthetic_batch(policy.config, 8, generator=generator)
    same = batch[image_key("wrist")]
    for view in policy.config.views:
        batch[image_key(view)] = same.clone()
    seen, handle = encoder_inputs(policy)
    policy.train().compute_loss(batch)
    handle.remove()
    assert set(seen) == set(policy.config.views)
    for view in policy.config.views:
        assert not torch.equal(seen[view], same), view
    assert not torch.equal(seen["wrist"], seen["external"])


def test_the_tactile_shift_moves_the_tactile_view_alone_along_its_rows(normalizer, generator):
    torch.manual_seed(0)
    config = policy_config("static_multimodal", size="tiny", horizon=4, tactile_shift=8)
    policy = Policy(config, normalizer)
    batch = synthetic_batch(policy.config, 8, generator=generator)
    seen, handle = encoder_inputs(policy)
    policy.train().compute_loss(batch)
    handle.remove()
    for view in policy.config.views:
        if view != "tactile":
            assert torch.equal(seen[view], batch[image_key(view)]), view
    tactile, shifted = batch[image_key("tactile")], seen["tactile"]
    assert not torch.equal(shifted, tactile)
    index = torch.arange(tactile.shape[1])
    for original, out in zip(tactile, shifted, strict=True):  # rows move, columns stay
        assert any(
            torch.equal(original[(index + dy).clamp(0, len(index) - 1)], out) for dy in range(-8, 9)
        )


def test_eval_mode_and_prediction_see_the_images_as_they_are(normalizer, generator):
    torch.manual_seed(0)
    config = policy_config("router_wrist_prompt", size="tiny", horizon=4, random_shift=4)
    shifted = Policy(config, normalizer)
    plain = Policy(PolicyConfig.from_dict({**config.to_dict(), "random_shift": 0}), normalizer)
    plain.load_state_dict(shifted.state_dict())
    batch = synthetic_batch(config, 3, generator=generator)
    noise = torch.randn(3, config.horizon, config.action_dim, generator=generator)
    for mode in ("train", "eval"):  # prediction never shifts, whatever the module's mode
        getattr(shifted, mode)(), getattr(plain, mode)()
        a, w = shifted.predict_action_chunk(obs_of(batch), noise=noise)
        b, v = plain.predict_action_chunk(obs_of(batch), noise=noise)
        assert torch.equal(a, b) and torch.equal(w, v)
    losses = []
    for policy in (shifted.eval(), plain.eval()):
        torch.manual_seed(5)
        losses.append(policy.compute_loss(batch)[0])
    assert torch.equal(losses[0], losses[1])


def test_a_training_step_is_deterministic_under_a_seed(normalizer, generator):
    torch.manual_seed(0)
    policy = Policy(policy_config("rgb_only", size="tiny", horizon=4, random_shift=2), normalizer)
    batch = synthetic_batch(policy.config, 4, generator=generator)
    losses = []
    for _ in range(2):
        torch.manual_seed(7)
        losses.append(policy.train().compute_loss(batch)[0])
    assert torch.equal(losses[0], losses[1])


@pytest.mark.parametrize("value", [-1, 9, 2.0])
def test_a_bad_shift_is_rejected(value):
    with pytest.raises(InvalidValueError, match="random_shift"):
        policy_config("rgb_only", size="tiny", random_shift=value)  # tiny: 32 px, at most 8


@pytest.mark.parametrize("value", [-1, 17, 2.0])
def test_a_bad_tactile_shift_is_rejected(value):
    with pytest.raises(InvalidValueError, match=r"tactile_shift=.* must be an int in \[0, 16\]"):
        policy_config("static_multimodal", size="tiny", tactile_shift=value)  # 32 px: at most 16


def test_the_option_survives_the_dict_and_a_checkpoint(normalizer, tmp_path):
    config = policy_config("router_wrist_prompt", size="tiny", random_shift=4, token_grid=4)
    assert PolicyConfig.from_dict(config.to_dict()) == config
    Policy(config, normalizer).save_pretrained(tmp_path)
    loaded = Policy.from_pretrained(tmp_path)
    assert loaded.config == config and loaded.augmentation.pad == 4
    assert PolicyConfig().random_shift == 0 and PolicyConfig().token_grid == 0  # off by default
    assert PolicyConfig().tactile_shift == 0
