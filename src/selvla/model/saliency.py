"""Where the CameraRouter looks: saliency of its weights over the pixels of the view it reads.

The router (paper III-B) maps the mean-pooled tokens of one view (the wrist camera for the
paper's router) and the prompt to weights w ∈ R^(K-1). Two well-known attribution methods give,
for each routed view k, a map over that view's pixels of how much w_k depends on them:

- occlusion sensitivity (Zeiler & Fergus, 2014): a `patch`×`patch` square filled with the
  image's mean colour slides over the image with `stride`; a pixel's saliency is the mean
  |w_k(occluded) − w_k(image)| over the squares that cover it. Model-agnostic, in weight units.
- integrated gradients (Sundararajan et al., 2017): (x − x′) ⊙ ∫₀¹ ∂w_k/∂x(x′ + α(x − x′)) dα,
  a midpoint Riemann sum of `steps` terms from the mean-colour image x′, summed over colour
  channels. Signed, it is complete: its sum is w_k(x) − w_k(x′) up to the Riemann error; the
  map is its absolute value.

Both use the same neutral fill (the image's own mean colour), and so does the deletion check
of faithfulness (`deletion_check`): hiding the window where a map puts most mass must change
the weight more than hiding windows of the same size at random places.

Knows nothing of envs, scenes or phases: it is given a function images → weights.
"""

from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from selvla.core.constants import OBS_STATE
from selvla.core.errors import InvalidValueError
from selvla.model.policy import Policy

WeightFn = Callable[[torch.Tensor], torch.Tensor]
"""float [B, H, W, 3] pixels in 0..255 → router weights [B, K-1]; differentiable in the pixels."""

METHODS = ("occlusion", "integrated_gradients")


def router_weight_fn(policy: Policy, prompt: str, state: torch.Tensor) -> WeightFn:
    """The router of `policy` as a function of the pixels of the view it reads, with the prompt
    and the state [state_dim] (raw units) held fixed and every sensor available.

    The weights are the router's own, before `skip_threshold` (which only zeroes small ones).
    """
    router = policy.router
    if router is None:
        raise InvalidValueError(
            f"preset {policy.config.name!r} has no router; saliency explains a router's weights"
        )
    ids, mask = (t.to(policy.device) for t in policy.tokenizer([prompt]))
    with torch.no_grad():
        prompt_tokens = policy.prompt_embedding(ids)
        normalized = policy.normalizer.normalize(OBS_STATE, state.to(policy.device)[None])
    view = router.reads_view
    routed = len(policy.config.routed_views)

    def weights(images: torch.Tensor) -> torch.Tensor:
        b = len(images)
        tokens = policy.image_encoder(images.to(policy.device), view)  # float pixels: no cast
        available = torch.ones((b, routed), dtype=torch.bool, device=policy.device)
        out, _ = router(
            tokens,
            prompt_tokens.expand(b, -1, -1),
            mask.expand(b, -1),
            normalized.expand(b, -1),
            available,
        )
        return out

    return weights


def _fill(image: torch.Tensor) -> torch.Tensor:
    """The neutral value that hides a region: the image's mean colour [3]."""
    return image.mean(dim=(0, 1))


def _check_image(image: torch.Tensor) -> tuple[int, int]:
    if image.ndim != 3 or image.shape[-1] != 3:
        raise InvalidValueError(f"image: expected float[H, W, 3], got {list(image.shape)}")
    return int(image.shape[0]), int(image.shape[1])


def _starts(size: int, window: int, stride: int) -> list[int]:
    """Window origins along one axis, the last one flush with the edge (every pixel covered)."""
    starts = list(range(0, size - window + 1, stride))
    return starts if starts[-1] == size - window else [*starts, size - window]


def window_masks(height: int, width: int, window: int, stride: int) -> torch.Tensor:
    """bool [n, H, W]: one square of side `window` per origin of the sliding grid."""
    if not 1 <= window <= min(height, width) or stride < 1:
        raise InvalidValueError(
            f"window {window} / stride {stride}: expected 1 <= window <= {min(height, width)}, "
            "stride >= 1"
        )
    origins = [
        (y, x) for y in _starts(height, window, stride) for x in _starts(width, window, stride)
    ]
    masks = torch.zeros((len(origins), height, width), dtype=torch.bool)
    for i, (y, x) in enumerate(origins):
        masks[i, y : y + window, x : x + window] = True
    return masks


@torch.no_grad()
def occlusion_saliency(
    fn: WeightFn, image: torch.Tensor, patch: int = 8, stride: int = 4, batch: int = 256
) -> torch.Tensor:
    """Occlusion sensitivity of every weight: image float [H, W, 3] (0..255) → [K-1, H, W] ≥ 0,
    the mean |Δw_k| over the occluding squares that cover each pixel."""
    height, width = _check_image(image)
    masks = window_masks(height, width, patch, stride)
    fill = _fill(image)
    base = fn(image[None])[0]
    deltas = []
    for chunk in masks.split(batch):
        occluded = torch.where(chunk[..., None], fill, image)
        deltas.append((fn(occluded) - base).abs())
    delta = torch.cat(deltas)  # [n, K-1]
    cover = masks.float()
    return torch.einsum("nk,nhw->khw", delta, cover) / cover.sum(0)


def integrated_gradients(
    fn: WeightFn, image: torch.Tensor, steps: int = 32, signed: bool = False
) -> torch.Tensor:
    """Integrated gradients of every weight: image float [H, W, 3] (0..255) → [K-1, H, W],
    summed over colour channels; absolute values unless `signed`."""
    _check_image(image)
    if steps < 1:
        raise InvalidValueError(f"integrated gradients: steps must be >= 1, got {steps}")
    baseline = _fill(image).expand_as(image)
    alphas = (torch.arange(steps, dtype=image.dtype, device=image.device) + 0.5) / steps
    path = (baseline + alphas[:, None, None, None] * (image - baseline)).detach()
    path.requires_grad_(True)
    weights = fn(path)  # [steps, K-1]
    maps = []
    for k in range(weights.shape[1]):
        (grad,) = torch.autograd.grad(weights[:, k].sum(), path, retain_graph=True)
        maps.append(((image - baseline) * grad.mean(0)).sum(-1))
    out = torch.stack(maps).detach()
    return out if signed else out.abs()


def saliency(
    fn: WeightFn, image: torch.Tensor, method: str = "occlusion", **kw: int
) -> torch.Tensor:
    """[K-1, H, W] ≥ 0 by `method` ("occlusion": patch, stride; "integrated_gradients": steps)."""
    if method == "occlusion":
        return occlusion_saliency(fn, image, **kw)
    if method == "integrated_gradients":
        return integrated_gradients(fn, image, steps=kw.get("steps", 32))
    raise InvalidValueError(f"saliency method {method!r}: expected one of {list(METHODS)}")


def top_window(saliency_map: torch.Tensor, window: int) -> tuple[int, int]:
    """Origin (y, x) of the `window`-sided square holding the most mass of a map [H, W]."""
    sums = F.avg_pool2d(saliency_map[None, None].float(), window, stride=1)[0, 0]
    index = int(torch.argmax(sums))
    return index // sums.shape[1], index % sums.shape[1]


@torch.no_grad()
def deletion_check(
    fn: WeightFn,
    image: torch.Tensor,
    saliency_map: torch.Tensor,
    window: int,
    rng: np.random.Generator,
    random_windows: int = 8,
    view: int | None = None,
) -> dict[str, float]:
    """Faithfulness: the weight change from hiding the map's top window vs random windows.

    image: float [H, W, 3]; saliency_map: [H, W] (of view `view`, or of all views together).
    The change is |Δw_view|, or the L1 change of the whole weight vector when `view` is None.
    Returns {"top": change, "random": mean change over `random_windows` uniformly placed
    windows of the same size}.
    """
    height, width = _check_image(image)
    origins = [top_window(saliency_map, window)]
    origins += [
        (int(rng.integers(0, height - window + 1)), int(rng.integers(0, width - window + 1)))
        for _ in range(random_windows)
    ]
    masks = torch.zeros((len(origins), height, width), dtype=torch.bool)
    for i, (y, x) in enumerate(origins):
        masks[i, y : y + window, x : x + window] = True
    base = fn(image[None])[0]
    delta = (fn(torch.where(masks[..., None], _fill(image), image)) - base).abs()
    change = delta.sum(-1) if view is None else delta[:, view]
    return {"top": float(change[0]), "random": float(change[1:].mean())}
