"""A few optimisation steps on tiny synthetic problems: the pieces learn together."""

import torch

from selvla.core.constants import CAMERA_LABELS, TASK
from selvla.model import Policy, policy_config
from selvla.model.profiling import synthetic_batch

PROMPTS = ("look at the external camera", "feel the heat", "touch the wire")


def test_the_router_learns_labels_that_the_prompt_determines(normalizer, generator):
    torch.manual_seed(0)
    config = policy_config("router_wrist_prompt", size="tiny", horizon=4, routing_loss_weight=1.0)
    policy = Policy(config, normalizer)
    batch = synthetic_batch(config, 12, generator=generator)
    which = torch.arange(12) % 3
    batch[TASK] = [PROMPTS[i] for i in which]
    batch[CAMERA_LABELS] = torch.nn.functional.one_hot(which, 3).float()
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        loss, metrics = policy.compute_loss(batch)
        first = first if first is not None else metrics["loss_routing"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert metrics["router_accuracy"] == 1.0
    assert metrics["loss_routing"] < first / 4


def test_the_action_loss_falls_when_fitting_one_batch(normalizer, generator):
    torch.manual_seed(0)
    config = policy_config("channel_concat", size="tiny", horizon=4)
    policy = Policy(config, normalizer)
    batch = synthetic_batch(config, 8, generator=generator)
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    losses = []
    for _ in range(80):
        loss, _ = policy.compute_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    # Flow matching keeps an irreducible part (fresh noise every step); the rest must fall.
    assert sum(losses[-10:]) / 10 < 0.85 * sum(losses[:10]) / 10
