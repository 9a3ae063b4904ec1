"""Open-loop action error on held-out demonstrations, per task and phase.

Closed-loop success compounds every error of a rollout, so near the floor it cannot tell a
policy that reads the thermal camera from one that guesses. This measures each policy's sampled
action chunk against the expert's next H actions on unseen layouts, phase by phase: a sensor
that decides only some phases shows up in those phases. Every policy gets the same noise.
"""

from collections import defaultdict
from typing import Any

import numpy as np
import torch

from selvla.core.constants import (
    ACTION,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    EPISODE_INDEX,
    PHASE,
    PHASES,
    ROUTED_VIEWS,
)
from selvla.core.errors import InvalidValueError
from selvla.data.dataset import Dataset
from selvla.eval.report import weight_agreement
from selvla.model import Policy

HELDOUT_SEED_START = 200_000
"""Held-out demonstrations start here: apart from training seeds (0..) and closed-loop
evaluation seeds (100000..)."""


def chunk_error(
    policy: Policy, predicted: torch.Tensor, target: torch.Tensor, is_pad: torch.Tensor
) -> torch.Tensor:
    """RMS over the valid steps and action dims of a chunk, in the policy's normalised units.

    predicted, target: [B, H, A] raw actions; is_pad: [B, H] bool. Returns [B].
    """
    diff = policy.normalizer.normalize(ACTION, predicted) - policy.normalizer.normalize(
        ACTION, target
    )
    valid = (~is_pad).float()
    per_step = diff.pow(2).mean(-1)
    return ((per_step * valid).sum(-1) / valid.sum(-1).clamp(min=1)).sqrt()


@torch.no_grad()
def action_error_by_phase(
    policy: Policy,
    dataset: Dataset,
    *,
    stride: int = 4,
    batch_size: int = 64,
    seed: int = 0,
) -> dict[str, Any]:
    """Mean chunk error (`chunk_error`) of `policy` on every `stride`-th frame of `dataset`.

    The dataset must load the policy's views and horizon, with camera labels (reported beside
    each phase as the share of its frames where each routed view is labelled active).
    Returns {"tasks": {task: {"phases": {phase: {"frames", "error", "labels": {view: share}}},
    "error", "frames", "router"}}, "error", "frames"}; "router" is `weight_agreement` of the
    router's weights with the labels on these true phases (None without a router).
    """
    if stride < 1:
        raise InvalidValueError(f"stride must be >= 1, got {stride}")
    if dataset.horizon != policy.config.horizon:
        raise InvalidValueError(
            f"dataset horizon {dataset.horizon} != the policy's horizon {policy.config.horizon}"
        )
    if dataset.labels is None:
        raise InvalidValueError("load the dataset with a label source (labels=...)")
    subset = torch.utils.data.Subset(dataset, range(0, len(dataset), stride))
    loader = torch.utils.data.DataLoader(subset, batch_size=batch_size, shuffle=False)
    generator = torch.Generator().manual_seed(seed)
    errors: dict[tuple[str, str], list[float]] = defaultdict(list)
    labels: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
    # per task, per frame: (router weights [K-1], oracle labels [K-1])
    routed: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    for batch in loader:
        target = batch[ACTION]
        noise = torch.randn(target.shape, generator=generator)
        predicted, weights = policy.predict_action_chunk(batch, noise=noise.to(policy.device))
        error = chunk_error(policy, predicted.cpu(), target, batch[ACTION_IS_PAD])
        for i, value in enumerate(error.tolist()):
            task = dataset.reader.episode(int(batch[EPISODE_INDEX][i])).task_name
            key = (task, PHASES[int(batch[PHASE][i])])
            errors[key].append(value)
            labels[key].append(batch[CAMERA_LABELS][i].numpy())
            if weights is not None:
                routed[task].append((weights[i].cpu().numpy(), batch[CAMERA_LABELS][i].numpy()))
    tasks = list(dict.fromkeys(task for task, _ in errors))
    result: dict[str, Any] = {}
    for task in tasks:
        phases = sorted((p for t, p in errors if t == task), key=PHASES.index)
        entry: dict[str, Any] = {"phases": {}}
        for phase in phases:
            values = errors[(task, phase)]
            share = np.mean(labels[(task, phase)], axis=0)
            entry["phases"][phase] = {
                "frames": len(values),
                "error": float(np.mean(values)),
                "labels": dict(zip(ROUTED_VIEWS, map(float, share), strict=True)),
            }
        values = [v for phase in phases for v in errors[(task, phase)]]
        entry.update(error=float(np.mean(values)), frames=len(values), router=None)
        if routed[task]:
            logged, oracle = (np.stack(column) for column in zip(*routed[task], strict=True))
            entry["router"] = weight_agreement(logged, oracle)
        result[task] = entry
    everything = [v for vs in errors.values() for v in vs]
    return {"tasks": result, "error": float(np.mean(everything)), "frames": len(everything)}
