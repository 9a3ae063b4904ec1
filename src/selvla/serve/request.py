"""One request of the policy server: an observation of one robot, checked and made a batch row.

Owns the server's validation boundary. A request is a msgpack map of the dataset's feature names
(`selvla.core.constants`), without a batch dimension: `observation.images.<view>` uint8 [S, S, 3],
`observation.state` float [state_dim], `task` the prompt string; optionally
`observation.image_mask.<view>` (bool: False = that sensor is missing), `noise` float32 [H, A]
(`selvla.eval.protocol.NOISE`); `observation.privileged` for a privileged policy and
`observation.previous_action` float [A] for a `previous_action` policy (required there, refused
elsewhere).

A routed view's key may be absent: that sensor is missing (its mask is False, its pixels
zeros). An absent anchor view, a wrong shape or dtype, a NaN state or an unknown key raises a
`ProtocolError` whose text names the key, what was expected and what arrived. Knows nothing of
sockets or of the model's networks.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from selvla.core.constants import (
    OBS_PREVIOUS_ACTION,
    OBS_PRIVILEGED,
    OBS_STATE,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.errors import UnknownNameError, check_name
from selvla.eval.protocol import NOISE, ProtocolError, ServerMetadata


@dataclass
class Request:
    """One checked request.

    Attributes:
        batch: the data contract with B = 1: `image_key(v)` uint8 [1, S, S, 3] and
            `image_mask_key(v)` bool [1] for every view, OBS_STATE float32 [1, state_dim],
            TASK [prompt], and OBS_PRIVILEGED float32 [1, 1] for a privileged policy.
        noise: float32 [1, H, A], or None (the server draws it).
    """

    batch: dict[str, Any]
    noise: torch.Tensor | None


def request_keys(meta: ServerMetadata) -> list[str]:
    """Every key a request may hold."""
    keys = [image_key(v) for v in meta.views] + [image_mask_key(v) for v in meta.views]
    keys += [OBS_STATE, TASK, NOISE]
    keys += [OBS_PRIVILEGED] if meta.privileged else []
    return keys + ([OBS_PREVIOUS_ACTION] if meta.previous_action else [])


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"{value.dtype}{list(value.shape)}"
    return type(value).__name__


def _array(message: dict[str, Any], key: str, shape: tuple[int, ...], kinds: str) -> np.ndarray:
    """`message[key]` as an array of `shape` whose dtype kind is one of `kinds`."""
    value = message[key]
    ok = isinstance(value, np.ndarray) and value.shape == shape and value.dtype.kind in kinds
    if not ok:
        want = {"u": "uint8", "f": "float", "b": "bool"}[kinds[0]]
        raise ProtocolError(f"{key!r}: expected {want}{list(shape)}, got {_describe(value)}")
    if kinds == "f" and not np.isfinite(value).all():
        raise ProtocolError(f"{key!r} contains NaN or infinite values")
    return np.array(value)  # a writable copy: the message's arrays view its bytes


def _check_keys(message: Any, meta: ServerMetadata) -> dict[str, Any]:
    if not isinstance(message, dict) or not all(isinstance(k, str) for k in message):
        raise ProtocolError(f"a request must be a map of feature names, got {_describe(message)}")
    allowed = request_keys(meta)
    for key in message:
        try:
            check_name("observation key", key, allowed)
        except UnknownNameError as error:
            raise ProtocolError(str(error)) from error
    required = {
        image_key(meta.anchor_view): " (the anchor view: always required)",
        OBS_STATE: f" (float[{meta.state_dim}], raw units)",
        TASK: " (the prompt string)",
    }
    for key, what in required.items():
        if key not in message:
            raise ProtocolError(f"the request lacks {key!r}{what}")
    return message


def _images(message: dict[str, Any], meta: ServerMetadata) -> dict[str, Any]:
    s = meta.image_size
    batch: dict[str, Any] = {}
    for view in meta.views:
        key, mask_key = image_key(view), image_mask_key(view)
        present = key in message
        if mask_key in message:
            flag = message[mask_key]
            if not isinstance(flag, bool | np.bool_):
                raise ProtocolError(f"{mask_key!r}: expected a bool, got {_describe(flag)}")
            present = present and bool(flag)
        pixels = _array(message, key, (s, s, 3), "u") if key in message else None
        if pixels is not None and pixels.dtype != np.uint8:
            raise ProtocolError(f"{key!r}: expected uint8{[s, s, 3]}, got {_describe(pixels)}")
        if pixels is None or not present:
            pixels = np.zeros((s, s, 3), np.uint8)
        batch[key] = torch.from_numpy(pixels[None])
        batch[image_mask_key(view)] = torch.tensor([present])
    return batch


def parse_request(message: Any, meta: ServerMetadata) -> Request:
    """Check an unpacked request against the served policy's `meta` and make it a batch row."""
    message = _check_keys(message, meta)
    batch = _images(message, meta)
    state = _array(message, OBS_STATE, (meta.state_dim,), "f").astype(np.float32)
    batch[OBS_STATE] = torch.from_numpy(state[None])
    if not isinstance(message[TASK], str):
        raise ProtocolError(f"{TASK!r}: expected the prompt string, got {_describe(message[TASK])}")
    batch[TASK] = [message[TASK]]
    if meta.privileged:
        if OBS_PRIVILEGED not in message:
            raise ProtocolError(f"the request lacks {OBS_PRIVILEGED!r} (a privileged policy)")
        hidden = _array(message, OBS_PRIVILEGED, (1,), "f").astype(np.float32)
        if hidden[0] not in (0.0, 1.0):
            raise ProtocolError(f"{OBS_PRIVILEGED!r}: expected 0 or 1, got {hidden[0]}")
        batch[OBS_PRIVILEGED] = torch.from_numpy(hidden[None])
    if meta.previous_action:
        if OBS_PREVIOUS_ACTION not in message:
            raise ProtocolError(f"the request lacks {OBS_PREVIOUS_ACTION!r} (this policy reads it)")
        previous = _array(message, OBS_PREVIOUS_ACTION, (meta.action_dim,), "f")
        batch[OBS_PREVIOUS_ACTION] = torch.from_numpy(previous.astype(np.float32)[None])
    noise = None
    if NOISE in message:
        shape = (meta.horizon, meta.action_dim)
        noise = torch.from_numpy(_array(message, NOISE, shape, "f").astype(np.float32)[None])
    return Request(batch, noise)
