"""The routed pi0's training loss: pi0's flow matching plus the routing loss (paper III-A, III-B).

    t ~ 0.999 · Beta(1.5, 1) + 0.001,  ε ~ N(0, I) over the padded [B, H, A_pad]
    x_t = t·ε + (1 − t)·a,  u = ε − a,  v = v(x_t, t | observation)     (LeRobot 0.6's PI0Pytorch)
    L_flow = mean of (v − u)² over the batch, the real steps and the first `action_dim` dims
    L      = L_flow + λ · L_focal(router output, camera labels),  λ = 0.1, α = 0.25, β = 2

`L_flow` is LeRobot 0.6's `PI0Policy.forward` loss (the squared error of `PI0Pytorch.forward`
truncated to the robot's action dims, then averaged) with one difference: steps the loader marks
`action_is_pad` (past an episode's end) are left out, as SelVLA's own policy leaves them out;
LeRobot averages over them too. Without padded steps both are the same number. `L_focal` is the
project's per-view binary focal loss on the routed views whose sensor is present: on the logits
for a sigmoid router, on the softmax weights for the paper's softmax router (each view's weight
is its probability), as `selvla.model.policy` computes it. The router learns from both terms:
from L_flow through the gated features, from L_focal directly.

Knows nothing of datasets, tokenisers or normalisation (`inputs` prepares the batch) or of
training loops.
"""

from dataclasses import dataclass

import torch

from selvla.core.errors import InvalidValueError
from selvla.model.flow_matching import interpolate, sample_time
from selvla.model.losses import binary_focal_loss, flow_matching_loss, router_accuracy
from selvla.model.pi0.observation import Pi0Observation
from selvla.model.pi0.routed_model import RoutedPi0Model


@dataclass(frozen=True)
class Pi0LossConfig:
    """Weights and constants of the loss; the defaults are the paper's and pi0's.

    Attributes:
        routing_weight: λ of L = L_flow + λ·L_focal; 0 trains the router from L_flow alone.
        focal_alpha / focal_gamma: the focal loss's α and β (paper: 0.25, 2).
        time_beta: (a, b) of the Beta distribution of t (LeRobot's time_sampling_beta_alpha and
            _beta: 1.5, 1); it is mapped into [0.001, 1] (scale 0.999, offset 0.001).
    """

    routing_weight: float = 0.1
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    time_beta: tuple[float, float] = (1.5, 1.0)

    def __post_init__(self) -> None:
        if self.routing_weight < 0:
            raise InvalidValueError(f"routing_weight={self.routing_weight} must be >= 0")
        if not 0 <= self.focal_alpha <= 1 or self.focal_gamma < 0:
            raise InvalidValueError(
                f"focal_alpha={self.focal_alpha} must lie in [0, 1] and "
                f"focal_gamma={self.focal_gamma} be >= 0"
            )
        if len(self.time_beta) != 2 or min(self.time_beta) <= 0:
            raise InvalidValueError(f"time_beta={self.time_beta} must be two positive numbers")


@dataclass(frozen=True)
class Pi0TrainingBatch:
    """One training batch on pi0's side of preprocessing (`inputs.Pi0Inputs` makes it).

    Attributes:
        observation: what the model reads.
        actions: [B, H, A_pad] normalised and zero-padded to the model's action_dim.
        action_dim: A, the robot's own action dims (the first A of A_pad); the loss reads only them.
        action_is_pad: [B, H] bool, True past an episode's end, or None (no padded step).
        camera_labels: [B, K-1] in {0, 1} in the routing's routed-view order, or None.
    """

    observation: Pi0Observation
    actions: torch.Tensor
    action_dim: int
    action_is_pad: torch.Tensor | None = None
    camera_labels: torch.Tensor | None = None


def routed_pi0_loss(
    model: RoutedPi0Model,
    batch: Pi0TrainingBatch,
    config: Pi0LossConfig | None = None,
    noise: torch.Tensor | None = None,
    t: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """L_flow + λ·L_focal of one batch, from one soft-path joint pass.

    noise: [B, H, A_pad] and t: [B], or None to draw them (the global torch RNG, as LeRobot's
    sample_noise and sample_time do). Returns (the scalar loss, float metrics: loss,
    loss_action, and with labels loss_routing and router_accuracy, and router_weight/<view>).
    """
    config = config or Pi0LossConfig()
    actions = batch.actions.float()
    c = model.config
    if actions.ndim != 3 or actions.shape[1:] != (c.horizon, c.action_dim):
        raise InvalidValueError(
            f"routed pi0 loss actions: expected float[B, {c.horizon}, {c.action_dim}] "
            f"(padded to the model's action_dim), got {list(actions.shape)}"
        )
    if not 0 < batch.action_dim <= c.action_dim:
        raise InvalidValueError(
            f"routed pi0 loss action_dim={batch.action_dim} must lie in [1, {c.action_dim}]"
        )
    routed = model.routing.routed_views
    labels = batch.camera_labels
    if config.routing_weight > 0 and labels is None:
        raise InvalidValueError(
            f"routing_weight={config.routing_weight} needs camera labels in the batch, "
            "or set routing_weight=0"
        )
    if labels is not None and tuple(labels.shape) != (len(actions), len(routed)):
        raise InvalidValueError(
            f"routed pi0 loss camera_labels: expected float[{len(actions)}, {len(routed)}] "
            f"(one per routed view {routed}), got {list(labels.shape)}"
        )
    if noise is None:
        noise = torch.randn_like(actions)
    if t is None:
        t = sample_time(len(actions), config.time_beta, actions.device)
    x_t, target = interpolate(actions, noise, t)
    prefix = model.route_prefix(batch.observation)
    velocity = model.joint_velocity(prefix.tokens, prefix.valid, batch.observation.state, x_t, t)
    is_pad = batch.action_is_pad
    if is_pad is None:
        is_pad = torch.zeros(actions.shape[:2], dtype=torch.bool, device=actions.device)
    real = slice(0, batch.action_dim)
    loss_action = flow_matching_loss(velocity.float()[..., real], target[..., real], is_pad)
    loss = loss_action
    metrics = {"loss_action": float(loss_action.detach())}
    weights = prefix.weights.float()
    for view, w in zip(routed, weights.mean(0).tolist(), strict=True):
        metrics[f"router_weight/{view}"] = w
    if labels is not None:
        labels = labels.to(weights)
        sigmoid = model.routing.router_activation == "sigmoid"
        output = {"logits": prefix.logits.float()} if sigmoid else {"probs": weights}
        loss_routing = binary_focal_loss(
            labels, config.focal_alpha, config.focal_gamma, valid=prefix.available, **output
        )
        if config.routing_weight > 0:
            loss = loss + config.routing_weight * loss_routing
        metrics["loss_routing"] = float(loss_routing.detach())
        metrics["router_accuracy"] = float(router_accuracy(weights, labels, prefix.available))
    metrics["loss"] = float(loss.detach())
    return loss, metrics
