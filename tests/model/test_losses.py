import pytest
import torch
import torch.nn.functional as F

from selvla.model.losses import binary_focal_loss, flow_matching_loss, router_accuracy


def torchvision_sigmoid_focal_loss(inputs, targets, alpha=0.25, gamma=2.0):
    """torchvision.ops.sigmoid_focal_loss (reduction="mean"), copied from its definition."""
    p = torch.sigmoid(inputs)
    ce_loss = F.binary_cross_entropy_with_logits(inputs, targets, reduction="none")
    p_t = p * targets + (1 - p) * (1 - targets)
    loss = ce_loss * ((1 - p_t) ** gamma)
    if alpha >= 0:
        alpha_t = alpha * targets + (1 - alpha) * (1 - targets)
        loss = alpha_t * loss
    return loss.mean()


def test_focal_loss_on_logits_matches_torchvision(generator):
    logits = torch.randn(64, 3, generator=generator) * 3
    targets = (torch.rand(64, 3, generator=generator) > 0.7).float()
    for alpha, gamma in ((0.25, 2.0), (0.5, 0.0), (0.9, 3.0)):
        ours = binary_focal_loss(targets, alpha, gamma, logits=logits)
        torch.testing.assert_close(
            ours, torchvision_sigmoid_focal_loss(logits, targets, alpha, gamma)
        )


def test_focal_loss_on_probabilities_matches_on_the_same_inputs(generator):
    logits = torch.randn(32, 3, generator=generator)
    targets = (torch.rand(32, 3, generator=generator) > 0.5).float()
    from_probs = binary_focal_loss(targets, 0.25, 2.0, probs=torch.sigmoid(logits))
    torch.testing.assert_close(from_probs, torchvision_sigmoid_focal_loss(logits, targets))


def test_focal_loss_is_finite_for_saturated_softmax_weights():
    probs = torch.tensor([[1.0, 0.0, 0.0]])
    loss = binary_focal_loss(torch.tensor([[0.0, 1.0, 0.0]]), 0.25, 2.0, probs=probs)
    assert torch.isfinite(loss) and loss > 0


def test_focal_loss_ignores_invalid_entries(generator):
    logits = torch.randn(4, 3, generator=generator)
    targets = torch.ones(4, 3)
    valid = torch.tensor([[True, False, True]] * 4)
    masked = binary_focal_loss(targets, 0.25, 2.0, logits=logits, valid=valid)
    subset = binary_focal_loss(targets[:, [0, 2]], 0.25, 2.0, logits=logits[:, [0, 2]])
    torch.testing.assert_close(masked, subset)


def test_flow_matching_loss_skips_padded_steps(generator):
    pred = torch.randn(2, 4, 7, generator=generator)
    target = torch.randn(2, 4, 7, generator=generator)
    is_pad = torch.tensor([[False, False, True, True], [False] * 4])
    garbage = target.clone()
    garbage[0, 2:] = 1e6  # padded steps may hold anything
    expected = torch.cat([(pred[0, :2] - target[0, :2]), pred[1] - target[1]]).pow(2).mean()
    torch.testing.assert_close(flow_matching_loss(pred, garbage, is_pad), expected)


def test_router_accuracy_is_per_view_agreement():
    weights = torch.tensor([[0.8, 0.1, 0.1], [0.4, 0.3, 0.3]])
    labels = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert router_accuracy(weights, labels).item() == pytest.approx(5 / 6)
    valid = torch.tensor([[True, True, True], [True, False, True]])
    assert router_accuracy(weights, labels, valid).item() == pytest.approx(1.0)
