"""The routed pi0's loss: LeRobot 0.6's flow matching plus 0.1 × the focal routing loss.

Reference formulas, written out here apart from the library (A the robot's action dims, the
first A of the model's padded A_pad):

    x_t = t·ε + (1 − t)·a,  u = ε − a,  v = model(observation, x_t, t)        [B, H, A_pad]
    L_flow  = mean over b, h < H, d < A of (u − v)²     (LeRobot: F.mse_loss(u, v, "none")
                                                          [:, :, :A].mean())
    FL(p, y) = −α_t (1 − p_t)^β log p_t,  p_t = p if y = 1 else 1 − p,  α_t = α if y = 1 else 1 − α
    L = L_flow + 0.1 · mean over present views of FL(w, y)   (softmax: p = w; sigmoid: σ(logit))
"""

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from selvla.core.errors import InvalidValueError
from selvla.model.pi0 import Pi0LossConfig, Pi0TrainingBatch, routed_pi0_loss

VIEWS = 4
REAL_DIMS = 5
"""Of the tiny model's 7 action dims; the last 2 are padding, as pi0's 32 are for a 7-D robot."""
ALPHA, BETA = 0.25, 2.0


def focal(p, y, valid=None):
    p_t = torch.where(y == 1, p, 1 - p)
    alpha_t = torch.where(y == 1, ALPHA, 1 - ALPHA)
    loss = -alpha_t * (1 - p_t) ** BETA * torch.log(p_t)
    if valid is None:
        return loss.mean()
    return loss[valid].mean()


@pytest.fixture
def batch(tiny_config, make_observation):
    """A batch with padded action dims, labels and every sensor present."""
    g = torch.Generator().manual_seed(3)
    c = tiny_config
    actions = torch.randn(2, c.horizon, c.action_dim, generator=g)
    actions[..., REAL_DIMS:] = 0
    labels = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
    return Pi0TrainingBatch(make_observation(views=VIEWS), actions, REAL_DIMS, camera_labels=labels)


@pytest.fixture
def time_and_noise(tiny_config):
    g = torch.Generator().manual_seed(4)
    return torch.randn(2, tiny_config.horizon, tiny_config.action_dim, generator=g), torch.tensor(
        [0.9, 0.3]
    )


def lerobot_flow_loss(model, batch, noise, t):
    tt = t[:, None, None]
    x_t = tt * noise + (1 - tt) * batch.actions
    u = noise - batch.actions
    v = model(batch.observation, x_t, t)
    return F.mse_loss(u, v, reduction="none")[:, :, : batch.action_dim].mean()


def test_the_loss_is_lerobots_flow_matching_plus_a_tenth_of_the_focal_loss(
    random_routed, batch, time_and_noise
):
    model = random_routed()
    noise, t = time_and_noise
    loss, metrics = routed_pi0_loss(model, batch, noise=noise, t=t)
    with torch.no_grad():
        weights = model.route_prefix(batch.observation).weights
        flow = lerobot_flow_loss(model, batch, noise, t)
    expected = flow + 0.1 * focal(weights, batch.camera_labels)
    torch.testing.assert_close(loss.detach(), expected)
    assert metrics["loss"] == pytest.approx(float(expected), rel=1e-5)
    assert metrics["loss_action"] == pytest.approx(float(flow), rel=1e-5)
    assert set(metrics) >= {"loss_routing", "router_accuracy", "router_weight/thermal"}


def test_a_sigmoid_router_is_scored_on_its_logits(random_routed, batch, time_and_noise):
    model = random_routed(router_activation="sigmoid")
    noise, t = time_and_noise
    _, metrics = routed_pi0_loss(model, batch, noise=noise, t=t)
    with torch.no_grad():
        logits = model.route_prefix(batch.observation).logits
    expected = focal(torch.sigmoid(logits), batch.camera_labels)
    assert metrics["loss_routing"] == pytest.approx(float(expected), rel=1e-5)


def test_an_absent_sensor_is_left_out_of_the_routing_loss(random_routed, batch, time_and_noise):
    model = random_routed()
    noise, t = time_and_noise
    masks = batch.observation.image_masks.clone()
    masks[0, 2] = False  # sample 0 has no thermal camera (routed view 1)
    obs = dataclasses.replace(batch.observation, image_masks=masks)
    _, metrics = routed_pi0_loss(
        model, dataclasses.replace(batch, observation=obs), noise=noise, t=t
    )
    with torch.no_grad():
        weights = model.route_prefix(obs).weights
    valid = masks[:, 1:]
    expected = focal(weights, batch.camera_labels, valid)
    assert metrics["loss_routing"] == pytest.approx(float(expected), rel=1e-5)


def test_padded_steps_and_padded_dims_are_left_out(random_routed, batch, time_and_noise):
    model = random_routed()
    noise, t = time_and_noise
    is_pad = torch.zeros(batch.actions.shape[:2], dtype=torch.bool)
    is_pad[1, -2:] = True
    padded = dataclasses.replace(batch, action_is_pad=is_pad, camera_labels=None)
    config = Pi0LossConfig(routing_weight=0)
    loss, _ = routed_pi0_loss(model, padded, config, noise=noise, t=t)
    tt = t[:, None, None]
    with torch.no_grad():
        v = model(batch.observation, tt * noise + (1 - tt) * batch.actions, t)
    squared = (noise - batch.actions - v)[..., :REAL_DIMS] ** 2
    torch.testing.assert_close(loss.detach(), squared[~is_pad].mean())


def test_the_router_learns_from_both_terms(random_routed, batch, time_and_noise):
    model = random_routed()
    noise, t = time_and_noise
    router = model.router.mlp[-1].weight
    for weight in (0.0, 0.1):
        model.zero_grad()
        loss, metrics = routed_pi0_loss(model, batch, Pi0LossConfig(weight), noise, t)
        loss.backward()
        assert router.grad is not None and bool(router.grad.abs().sum() > 0), weight
    assert metrics["loss"] > metrics["loss_action"]


def test_drawn_noise_and_times_follow_the_global_rng(random_routed, batch):
    model = random_routed()
    torch.manual_seed(0)
    first, _ = routed_pi0_loss(model, batch)
    torch.manual_seed(0)
    again, _ = routed_pi0_loss(model, batch)
    torch.testing.assert_close(first, again)


def test_bad_batches_are_named(random_routed, batch):
    model = random_routed()
    with pytest.raises(InvalidValueError, match="needs camera labels"):
        routed_pi0_loss(model, dataclasses.replace(batch, camera_labels=None))
    with pytest.raises(InvalidValueError, match=r"actions: expected float\[B, 4, 7\]"):
        routed_pi0_loss(model, dataclasses.replace(batch, actions=batch.actions[..., :5]))
    with pytest.raises(InvalidValueError, match=r"camera_labels: expected float\[2, 3\]"):
        routed_pi0_loss(model, dataclasses.replace(batch, camera_labels=torch.zeros(2, 4)))
    with pytest.raises(InvalidValueError, match="action_dim=8"):
        routed_pi0_loss(model, dataclasses.replace(batch, action_dim=8))
    with pytest.raises(InvalidValueError, match="routing_weight"):
        Pi0LossConfig(routing_weight=-1)


def test_gradient_checkpointing_gives_the_same_loss_and_gradients(
    random_routed, batch, time_and_noise
):
    noise, t = time_and_noise
    results = []
    for recompute in (False, True):
        model = random_routed().train()
        model.gradient_checkpointing = recompute
        loss, _ = routed_pi0_loss(model, batch, noise=noise, t=t)
        loss.backward()
        grads = {n: p.grad for n, p in model.named_parameters() if p.grad is not None}
        results.append((loss.detach(), grads))
    (loss, grads), (recomputed_loss, recomputed) = results
    torch.testing.assert_close(recomputed_loss, loss)
    assert grads.keys() == recomputed.keys()
    for name, grad in grads.items():
        torch.testing.assert_close(recomputed[name], grad, msg=name)


def test_under_bf16_autocast_the_loss_stays_float32_and_finite(random_routed, batch):
    # What Accelerate's mixed_precision="bf16" wraps the forward in, here on the CPU.
    model = random_routed().train()
    model.gradient_checkpointing = True
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, _ = routed_pi0_loss(model, batch)
    loss.backward()
    assert loss.dtype == torch.float32 and bool(torch.isfinite(loss))
    assert model.router.mlp[-1].weight.grad is not None
