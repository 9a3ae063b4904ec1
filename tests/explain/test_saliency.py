"""Saliency of the router's weights (`selvla.model.saliency`): concentrated where a router built
to depend on one image region looks, of the documented shapes and ranges, and faithful."""

import numpy as np
import pytest
import torch
from torch import nn

from selvla.core.errors import InvalidValueError
from selvla.model import Policy, policy_config
from selvla.model.profiling import synthetic_normalizer
from selvla.model.saliency import (
    deletion_check,
    integrated_gradients,
    occlusion_saliency,
    router_weight_fn,
    saliency,
    window_masks,
)

SIZE = 32
REGION = (slice(4, 12), slice(18, 28))
"""Rows 4..11, columns 18..27: the only pixels the hand-built routers read."""


def region_mask(grow: int = 0) -> torch.Tensor:
    mask = torch.zeros((SIZE, SIZE), dtype=torch.bool)
    rows, cols = REGION
    mask[
        max(rows.start - grow, 0) : rows.stop + grow, max(cols.start - grow, 0) : cols.stop + grow
    ] = True
    return mask


def make_image() -> torch.Tensor:
    """Noise everywhere, a bright square over part of the region: something there to see."""
    rng = np.random.default_rng(0)
    image = rng.uniform(20, 90, (SIZE, SIZE, 3))
    image[5:10, 20:26] = [230, 180, 40]
    return torch.tensor(image, dtype=torch.float32)


class RegionRouter(nn.Module):
    """Softmax weights over 3 views from the mean colour of REGION alone."""

    def __init__(self) -> None:
        super().__init__()
        self.mix = nn.Linear(3, 3)
        with torch.no_grad():
            self.mix.weight.copy_(torch.tensor([[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]]) / 100)
            self.mix.bias.zero_()

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        rows, cols = REGION
        return self.mix(images[:, rows, cols].mean(dim=(1, 2))).softmax(-1)


class RegionOnlyEncoder(nn.Module):
    """A policy's own image encoder that sees only REGION (grey elsewhere)."""

    def __init__(self, encoder: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder

    def forward(self, images: torch.Tensor, view: str) -> torch.Tensor:
        keep = region_mask()[None, :, :, None]
        return self.encoder(
            torch.where(keep, images.float(), torch.full_like(images.float(), 128.0)), view
        )


@pytest.fixture(scope="module")
def region_policy() -> Policy:
    torch.manual_seed(0)
    policy = Policy(policy_config("router_wrist_prompt", size="tiny"), synthetic_normalizer())
    policy.image_encoder = RegionOnlyEncoder(policy.image_encoder)  # type: ignore[assignment]
    return policy.eval()


def mass_in(maps: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Share of each map's mass inside mask: maps [K, H, W] → [K]."""
    return maps[:, mask].sum(-1) / maps.flatten(1).sum(-1)


def test_window_masks_cover_every_pixel():
    masks = window_masks(SIZE, SIZE, 8, 6)
    assert masks.shape[1:] == (SIZE, SIZE)
    assert bool(masks.any(0).all())
    assert int(masks[0].sum()) == 64


@pytest.mark.parametrize("method", ["occlusion", "integrated_gradients"])
def test_hand_built_router_saliency_is_in_its_region(method):
    fn = RegionRouter()
    maps = saliency(fn, make_image(), method)
    assert maps.shape == (3, SIZE, SIZE)
    assert bool(torch.isfinite(maps).all()) and float(maps.min()) >= 0
    if method == "occlusion":  # an occluding square reaches 7 px past the pixels it changes
        assert float(maps.max()) <= 1.0  # |Δ| of a softmax weight
        assert bool((mass_in(maps, region_mask(grow=7)) > 0.999).all())
        # 8 % of the area holds over 35 % of the mass (patches 8 px wide on a 8×10 region)
        assert bool((mass_in(maps, region_mask()) > 0.35).all())
    else:  # a gradient is exactly zero off the region
        assert bool((mass_in(maps, region_mask()) > 1 - 1e-6).all())
    peak = maps.sum(0).flatten().argmax()
    assert bool(region_mask(grow=2).flatten()[peak])


@pytest.mark.parametrize("method", ["occlusion", "integrated_gradients"])
def test_policy_router_built_to_read_one_region(region_policy, method):
    fn = router_weight_fn(region_policy, "rotate the valve on the hot side", torch.zeros(7))
    maps = saliency(fn, make_image(), method)
    assert maps.shape == (3, SIZE, SIZE)
    assert float(maps.sum()) > 0
    grow = 7 if method == "occlusion" else 0
    assert bool((mass_in(maps, region_mask(grow)) > 0.999).all())


def test_integrated_gradients_is_complete(region_policy):
    """Signed attributions sum to w(x) − w(mean-colour image) (the method's axiom)."""
    fn = router_weight_fn(region_policy, "sort the batteries", torch.zeros(7))
    image = make_image()
    signed = integrated_gradients(fn, image, steps=64, signed=True)
    with torch.no_grad():
        difference = fn(image[None])[0] - fn(image.mean((0, 1)).expand_as(image)[None])[0]
    assert float(difference.abs().max()) > 1e-4  # the test has something to check
    torch.testing.assert_close(signed.sum((1, 2)), difference, atol=2e-3, rtol=0.05)


def test_deletion_check_top_window_beats_random_windows():
    fn = RegionRouter()
    image = make_image()
    maps = occlusion_saliency(fn, image, patch=4, stride=2)
    for view in (None, 0):
        result = deletion_check(
            fn, image, maps.sum(0) if view is None else maps[0], 8, np.random.default_rng(0),
            random_windows=16, view=view,
        )  # fmt: skip
        assert result["top"] > 2 * result["random"] > 0


def test_deletion_check_flags_an_unfaithful_map():
    """A map that points away from the region fails the check: it is not a tautology."""
    fn = RegionRouter()
    wrong = (~region_mask(grow=8)).float()
    result = deletion_check(fn, make_image(), wrong, 8, np.random.default_rng(0), 16)
    assert result["top"] < result["random"]


def test_errors_name_the_problem(region_policy):
    fn = RegionRouter()
    with pytest.raises(InvalidValueError, match="occlusion"):
        saliency(fn, make_image(), "gradcam")
    with pytest.raises(InvalidValueError, match=r"float\[H, W, 3\]"):
        occlusion_saliency(fn, make_image()[..., :2])
    baseline = Policy(policy_config("channel_concat", size="tiny"), synthetic_normalizer())
    with pytest.raises(InvalidValueError, match="no router"):
        router_weight_fn(baseline, "x", torch.zeros(7))
