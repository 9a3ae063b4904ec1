"""Open-loop action error on held-out demonstrations, per task and phase.

Closed-loop success compounds every error of a rollout, so near the floor it cannot tell a
policy that reads the thermal camera from one that guesses. This measures each policy's sampled
action chunk against the expert's next H actions on unseen layouts, phase by phase: a sensor
that decides only some phases shows up in those phases. Every policy gets the same noise,
scaled by its own `noise_temperature`; a second, independent draw measures how much of the error
is the sampler's: two chunks of a well-fitted flow on a deterministic expert's data agree.

Normalised error weighs every joint by the inverse of its spread in the demonstrations, so it
is also reported in physical units: per joint in rad, the gripper in command units, and the tool
tip in mm through the arm's forward kinematics (`selvla.sim.kinematics`).
"""

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from selvla.core.constants import (
    ACTION,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    EPISODE_INDEX,
    OBS_PRIVILEGED,
    PHASE,
    PHASES,
    ROUTED_VIEWS,
)
from selvla.core.errors import InvalidValueError
from selvla.data.dataset import Dataset
from selvla.eval.report import weight_agreement
from selvla.model import Policy
from selvla.sim.kinematics import ARM_DOF, tcp_position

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


def _rms_over_valid_steps(squared: torch.Tensor, is_pad: torch.Tensor) -> torch.Tensor:
    """squared: [B, H, ...] squared errors; is_pad: [B, H] → [B, ...] RMS over valid steps."""
    valid = (~is_pad).float().reshape(*is_pad.shape, *([1] * (squared.ndim - 2)))
    return ((squared * valid).sum(1) / valid.sum(1).clamp(min=1)).sqrt()


def joint_error(
    predicted: torch.Tensor, target: torch.Tensor, is_pad: torch.Tensor
) -> torch.Tensor:
    """RMS over the valid steps of a chunk, per action dim, in raw units (rad for the joints,
    command units for the gripper).

    predicted, target: [B, H, A] raw actions; is_pad: [B, H] bool. Returns [B, A].
    """
    return _rms_over_valid_steps((predicted - target).pow(2), is_pad)


def tool_tip_error_mm(
    predicted: torch.Tensor, target: torch.Tensor, is_pad: torch.Tensor
) -> torch.Tensor:
    """RMS over the valid steps of a chunk of the distance, in mm, between the tool tips the
    predicted and the expert's target joint angles put the arm at (forward kinematics).

    predicted, target: [B, H, A] raw actions (the first 6 dims joint angles in rad);
    is_pad: [B, H] bool. Returns [B].
    """
    tips = [
        torch.from_numpy(tcp_position(actions[..., :ARM_DOF].double().numpy()))
        for actions in (predicted, target)
    ]
    distance_mm = 1000.0 * (tips[0] - tips[1]).norm(dim=-1)
    return _rms_over_valid_steps(distance_mm.pow(2), is_pad).float()


_METRICS = (
    "frames",
    "error",
    "joint_error_rad",
    "gripper_error",
    "tool_tip_error_mm",
    "tool_tip_spread_mm",
)


@dataclass
class _Frames:
    """What the probe measured on the frames of one (task, phase)."""

    errors: list[float] = field(default_factory=list)
    joint_errors: list[np.ndarray] = field(default_factory=list)  # [A] raw units each
    tip_errors_mm: list[float] = field(default_factory=list)
    tip_spreads_mm: list[float] = field(default_factory=list)
    labels: list[np.ndarray] = field(default_factory=list)

    def extend(self, other: "_Frames") -> None:
        self.errors += other.errors
        self.joint_errors += other.joint_errors
        self.tip_errors_mm += other.tip_errors_mm
        self.tip_spreads_mm += other.tip_spreads_mm
        self.labels += other.labels

    def summary(self) -> dict[str, Any]:
        """Means over the frames: "frames", "error" (normalised), "joint_error_rad" [6],
        "gripper_error" (command units), "tool_tip_error_mm", "tool_tip_spread_mm"."""
        if not self.errors:  # nothing measured (an empty dataset)
            return dict.fromkeys(_METRICS, float("nan")) | {
                "frames": 0,
                "joint_error_rad": [float("nan")] * ARM_DOF,
            }
        joints = np.mean(self.joint_errors, axis=0)
        return {
            "frames": len(self.errors),
            "error": float(np.mean(self.errors)),
            "joint_error_rad": [float(v) for v in joints[:ARM_DOF]],
            "gripper_error": float(joints[ARM_DOF]),
            "tool_tip_error_mm": float(np.mean(self.tip_errors_mm)),
            "tool_tip_spread_mm": float(np.mean(self.tip_spreads_mm)),
        }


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
    each phase as the share of its frames where each routed view is labelled active), and,
    for a privileged policy, record the hidden variable (its samples then carry it).
    Returns {"tasks": {task: {"phases": {phase: {METRICS, "labels": {view: share}}}, METRICS,
    "router"}}, METRICS}, where METRICS are the frame means of `_Frames.summary`: "frames",
    "error" (`chunk_error`, normalised), "joint_error_rad" (`joint_error` of the 6 joints, rad),
    "gripper_error" (command units), "tool_tip_error_mm" (`tool_tip_error_mm`) and
    "tool_tip_spread_mm" (the same distance between the chunks of two independent noise draws,
    each scaled by the policy's `noise_temperature`: the error the sampler alone adds). "router" is
    `weight_agreement` of the router's weights with the labels on these true phases (None
    without a router).
    """
    if stride < 1:
        raise InvalidValueError(f"stride must be >= 1, got {stride}")
    if dataset.horizon != policy.config.horizon:
        raise InvalidValueError(
            f"dataset horizon {dataset.horizon} != the policy's horizon {policy.config.horizon}"
        )
    if dataset.labels is None:
        raise InvalidValueError("load the dataset with a label source (labels=...)")
    if policy.config.privileged and not dataset.reader.has_privileged:
        raise InvalidValueError(
            f"{dataset.reader.root}: no {OBS_PRIVILEGED!r} feature (the task's hidden variable) "
            "for the privileged policy, or the episode's bit of an older collection; re-collect "
            "the held-out set with `selvla collect`"
        )
    subset = torch.utils.data.Subset(dataset, range(0, len(dataset), stride))
    loader = torch.utils.data.DataLoader(subset, batch_size=batch_size, shuffle=False)
    generator = torch.Generator().manual_seed(seed)
    twin_generator = torch.Generator().manual_seed(seed + 1)  # the second draw's own stream
    frames: dict[tuple[str, str], _Frames] = defaultdict(_Frames)
    # per task, per frame: (router weights [K-1], oracle labels [K-1])
    routed: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    for batch in loader:
        target, is_pad = batch[ACTION], batch[ACTION_IS_PAD]
        noise, twin_noise = (
            torch.randn(target.shape, generator=g) * policy.config.noise_temperature
            for g in (generator, twin_generator)
        )
        predicted, weights = policy.predict_action_chunk(batch, noise=noise.to(policy.device))
        predicted = predicted.cpu()
        twin, _ = policy.predict_action_chunk(batch, noise=twin_noise.to(policy.device))
        error = chunk_error(policy, predicted, target, is_pad)
        joints = joint_error(predicted, target, is_pad)
        tips = tool_tip_error_mm(predicted, target, is_pad)
        spreads = tool_tip_error_mm(predicted, twin.cpu(), is_pad)
        for i, value in enumerate(error.tolist()):
            task = dataset.reader.episode(int(batch[EPISODE_INDEX][i])).task_name
            entry = frames[(task, PHASES[int(batch[PHASE][i])])]
            entry.errors.append(value)
            entry.joint_errors.append(joints[i].numpy())
            entry.tip_errors_mm.append(float(tips[i]))
            entry.tip_spreads_mm.append(float(spreads[i]))
            entry.labels.append(batch[CAMERA_LABELS][i].numpy())
            if weights is not None:
                routed[task].append((weights[i].cpu().numpy(), batch[CAMERA_LABELS][i].numpy()))
    return _by_task(frames, routed)


def select_metrics(errors: dict[str, Any], keys: Sequence[str]) -> dict[str, Any]:
    """The `keys` of an `action_error_by_phase` result, overall and under "tasks" per task."""
    return {
        **{key: errors[key] for key in keys},
        "tasks": {task: {k: v[k] for k in keys} for task, v in errors["tasks"].items()},
    }


def _by_task(
    frames: dict[tuple[str, str], _Frames], routed: dict[str, list[tuple[np.ndarray, np.ndarray]]]
) -> dict[str, Any]:
    """`action_error_by_phase`'s result from its per-(task, phase) frames."""
    tasks = list(dict.fromkeys(task for task, _ in frames))
    result: dict[str, Any] = {}
    everything = _Frames()
    for task in tasks:
        phases = sorted((p for t, p in frames if t == task), key=PHASES.index)
        entry: dict[str, Any] = {"phases": {}}
        whole = _Frames()
        for phase in phases:
            measured = frames[(task, phase)]
            share = np.mean(measured.labels, axis=0)
            entry["phases"][phase] = measured.summary() | {
                "labels": dict(zip(ROUTED_VIEWS, map(float, share), strict=True)),
            }
            whole.extend(measured)
        entry.update(whole.summary(), router=None)
        if routed[task]:
            logged, oracle = (np.stack(column) for column in zip(*routed[task], strict=True))
            entry["router"] = weight_agreement(logged, oracle)
        result[task] = entry
        everything.extend(whole)
    return {"tasks": result} | everything.summary()
