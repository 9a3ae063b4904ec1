"""The typed model input: a batch dict of the data contract, checked and converted once.

Owns validation at the model boundary: a missing view key, a wrong image size or dtype, a NaN
state or a prompt of the wrong type raises `InvalidValueError` naming the key and what was
expected. Knows nothing of the networks.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from selvla.core.constants import (
    ACTION,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    OBS_PREVIOUS_ACTION,
    OBS_PRIVILEGED,
    OBS_STATE,
    ROUTED_VIEWS,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.errors import InvalidValueError
from selvla.model.config import PolicyConfig


@dataclass
class Observation:
    """One batch on the policy's device.

    Attributes:
        images: view → [B, S, S, 3] uint8.
        image_masks: view → [B] bool (False = sensor missing; its features are zeroed).
        state: [B, state_dim] float32, raw units.
        prompts: B strings.
        actions: [B, H, A] float32 raw, or None at inference.
        action_is_pad: [B, H] bool, or None.
        camera_labels: [B, K-1] float32 in the config's routed-view order, or None.
        privileged: [B, 1] float32 in {0, 1}, the task's hidden variable, read only for a
            privileged policy (the skill ceiling); None otherwise.
        previous_action: [B, A] float32 raw, the action executed at the previous step, read only
            for a `previous_action` policy; None otherwise.
    """

    images: dict[str, torch.Tensor]
    image_masks: dict[str, torch.Tensor]
    state: torch.Tensor
    prompts: list[str]
    actions: torch.Tensor | None = None
    action_is_pad: torch.Tensor | None = None
    camera_labels: torch.Tensor | None = None
    privileged: torch.Tensor | None = None
    previous_action: torch.Tensor | None = None

    @property
    def batch_size(self) -> int:
        return self.state.shape[0]


def _tensor(batch: Mapping[str, Any], key: str) -> torch.Tensor:
    if key not in batch:
        present = ", ".join(sorted(map(str, batch))) or "none"
        raise InvalidValueError(f"model input lacks {key!r}; keys present: {present}")
    value = batch[key]
    if isinstance(value, np.ndarray):
        value = torch.from_numpy(value)
    if not isinstance(value, torch.Tensor):
        raise InvalidValueError(
            f"model input {key!r}: expected a tensor, got {type(value).__name__}"
        )
    return value


def _describe(x: torch.Tensor) -> str:
    return f"{str(x.dtype).removeprefix('torch.')}{list(x.shape)}"


def _check_shape(key: str, x: torch.Tensor, shape: Sequence[int | str], dtype: str) -> None:
    ok = x.ndim == len(shape) and all(
        isinstance(want, str) or got == want for got, want in zip(x.shape, shape, strict=True)
    )
    if not ok:
        raise InvalidValueError(
            f"model input {key!r}: expected {dtype}[{', '.join(map(str, shape))}], "
            f"got {_describe(x)}"
        )


def _check_finite(key: str, x: torch.Tensor) -> None:
    # Meta tensors (FLOP counting) have no values to check.
    if x.device.type != "meta" and not bool(torch.isfinite(x).all()):
        raise InvalidValueError(f"model input {key!r} contains NaN or infinite values")


def _prompts(batch: Mapping[str, Any], size: int) -> list[str]:
    if TASK not in batch:
        raise InvalidValueError(f"model input lacks {TASK!r} (the prompt strings)")
    prompts = batch[TASK]
    if isinstance(prompts, str) and size == 1:
        prompts = [prompts]
    if (
        isinstance(prompts, str)
        or not isinstance(prompts, Sequence)
        or not all(isinstance(p, str) for p in prompts)
    ):
        raise InvalidValueError(
            f"model input {TASK!r}: expected a list of {size} prompt strings, "
            f"got {type(prompts).__name__}"
        )
    if len(prompts) != size:
        raise InvalidValueError(
            f"model input {TASK!r}: {len(prompts)} prompts for a batch of {size}"
        )
    return list(prompts)


def _require(batch: Mapping[str, Any], key: str, what: str, reader: str) -> None:
    """Raise naming `key` (`what` it is, which `reader` reads) and the keys present when
    `batch` lacks it."""
    if key not in batch:
        present = ", ".join(sorted(map(str, batch))) or "none"
        raise InvalidValueError(
            f"model input lacks {key!r} ({what}), which {reader} reads; keys present: {present}"
        )


def _privileged(batch: Mapping[str, Any], size: int) -> torch.Tensor:
    what = "float32[B, 1], the task's hidden variable"
    _require(batch, OBS_PRIVILEGED, what, "a privileged policy")
    x = _tensor(batch, OBS_PRIVILEGED)
    _check_shape(OBS_PRIVILEGED, x, (size, 1), "float32")
    if x.device.type != "meta" and not bool(((x == 0) | (x == 1)).all()):
        raise InvalidValueError(f"model input {OBS_PRIVILEGED!r}: expected values 0 or 1")
    return x


def _previous_action(batch: Mapping[str, Any], size: int, action_dim: int) -> torch.Tensor:
    what = f"float32[B, {action_dim}], the action executed at the previous step"
    _require(batch, OBS_PREVIOUS_ACTION, what, "this policy")
    x = _tensor(batch, OBS_PREVIOUS_ACTION)
    _check_shape(OBS_PREVIOUS_ACTION, x, (size, action_dim), "float32")
    _check_finite(OBS_PREVIOUS_ACTION, x)
    return x


def parse_observation(
    batch: Mapping[str, Any], config: PolicyConfig, device: torch.device, training: bool = False
) -> Observation:
    """Check a batch dict of the data contract and move it to `device`.

    Images must be uint8 [B, S, S, 3] with S = the config's image size; masks, when present,
    bool [B]. A privileged policy also reads `observation.privileged` float32 [B, 1] (0 or 1),
    a `previous_action` policy `observation.previous_action` float32 [B, A]; any other policy
    ignores them. With `training`, `action` [B, H, A] is required and
    `action_is_pad` [B, H] and the camera labels [B, K-1] are read when present.
    """
    if not isinstance(batch, Mapping):
        raise InvalidValueError(
            f"model input must be a dict of tensors, got {type(batch).__name__}"
        )
    state = _tensor(batch, OBS_STATE)
    _check_shape(OBS_STATE, state, ("B", config.state_dim), "float32")
    _check_finite(OBS_STATE, state)
    size = state.shape[0]
    s = config.dims.image_size
    images, masks = {}, {}
    for view in config.views:
        key = image_key(view)
        x = _tensor(batch, key)
        _check_shape(key, x, (size, s, s, 3), "uint8")
        if x.dtype != torch.uint8:
            raise InvalidValueError(
                f"model input {key!r}: expected uint8 pixels, got {_describe(x)}"
            )
        images[view] = x.to(device)
        mask_key = image_mask_key(view)
        if mask_key in batch:
            mask = _tensor(batch, mask_key)
            _check_shape(mask_key, mask, (size,), "bool")
            masks[view] = mask.to(device=device, dtype=torch.bool)
        else:
            masks[view] = torch.ones(size, dtype=torch.bool, device=device)
    obs = Observation(images, masks, state.to(device, torch.float32), _prompts(batch, size))
    if config.privileged:
        obs.privileged = _privileged(batch, size).to(device, torch.float32)
    if config.previous_action:
        obs.previous_action = _previous_action(batch, size, config.action_dim).to(
            device, torch.float32
        )
    if training:
        actions = _tensor(batch, ACTION)
        _check_shape(ACTION, actions, (size, config.horizon, config.action_dim), "float32")
        _check_finite(ACTION, actions)
        obs.actions = actions.to(device, torch.float32)
        if ACTION_IS_PAD in batch:
            pad = _tensor(batch, ACTION_IS_PAD)
            _check_shape(ACTION_IS_PAD, pad, (size, config.horizon), "bool")
            obs.action_is_pad = pad.to(device=device, dtype=torch.bool)
        if CAMERA_LABELS in batch and config.has_router:
            labels = _tensor(batch, CAMERA_LABELS)
            _check_shape(CAMERA_LABELS, labels, (size, len(ROUTED_VIEWS)), "float32")
            _check_finite(CAMERA_LABELS, labels)
            # Labels always come in ROUTED_VIEWS order; a policy may route a subset of them.
            columns = [ROUTED_VIEWS.index(v) for v in config.routed_views]
            obs.camera_labels = labels[:, columns].to(device, torch.float32)
    return obs
