"""Training losses and the router's label metric.

L_total = L_action + λ·L_routing (paper III-A): a flow-matching MSE masked by `action_is_pad`,
and a per-view binary focal loss (paper III-B, α = 0.25, β = 2) that works on softmax weights as
well as on sigmoid logits. Knows nothing of the networks that produce the tensors.
"""

import torch
import torch.nn.functional as F

_LOG_EPS = 1e-6
"""Softmax weights can reach exactly 0 or 1; clamp before the log so the loss stays finite."""


def flow_matching_loss(
    predicted: torch.Tensor, target: torch.Tensor, is_pad: torch.Tensor
) -> torch.Tensor:
    """predicted, target: [B, H, A]; is_pad: [B, H] bool → scalar MSE over real steps only."""
    valid = (~is_pad).to(predicted.dtype)[..., None]
    squared = (predicted - target).pow(2) * valid
    return squared.sum() / (valid.sum() * predicted.shape[-1]).clamp_min(1.0)


def binary_focal_loss(
    targets: torch.Tensor,
    alpha: float,
    gamma: float,
    *,
    probs: torch.Tensor | None = None,
    logits: torch.Tensor | None = None,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """Per-view binary focal loss, the mean over valid entries.

    FL = −α_t (1 − p_t)^γ log p_t, p_t = p if y = 1 else 1 − p, α_t = α if y = 1 else 1 − α
    (torchvision.ops.sigmoid_focal_loss's definition). Pass `logits` for sigmoid routers (stable
    log-sigmoid) or `probs` for softmax routers, where each view's weight is its probability.

    targets: [B, K-1] in {0, 1} (soft values allowed); probs or logits: [B, K-1];
    valid: [B, K-1] bool or None (False entries, e.g. missing sensors, are left out).
    """
    if (probs is None) == (logits is None):
        raise TypeError("pass exactly one of probs= or logits=")
    if logits is not None:
        p = torch.sigmoid(logits)
        ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    else:
        assert probs is not None
        p = probs
        clamped = probs.clamp(_LOG_EPS, 1 - _LOG_EPS)
        ce = -(targets * clamped.log() + (1 - targets) * (1 - clamped).log())
    p_t = p * targets + (1 - p) * (1 - targets)
    alpha_t = alpha * targets + (1 - alpha) * (1 - targets)
    loss = alpha_t * (1 - p_t).pow(gamma) * ce
    if valid is None:
        return loss.mean()
    weight = valid.to(loss.dtype)
    return (loss * weight).sum() / weight.sum().clamp_min(1.0)


def router_accuracy(
    weights: torch.Tensor, targets: torch.Tensor, valid: torch.Tensor | None = None
) -> torch.Tensor:
    """Per-view agreement of (weight ≥ 0.5) with (label ≥ 0.5), averaged over valid entries.

    weights, targets: [B, K-1]; valid: [B, K-1] bool or None → scalar in [0, 1].
    """
    agree = ((weights >= 0.5) == (targets >= 0.5)).to(torch.float32)
    if valid is None:
        return agree.mean()
    weight = valid.to(torch.float32)
    return (agree * weight).sum() / weight.sum().clamp_min(1.0)
