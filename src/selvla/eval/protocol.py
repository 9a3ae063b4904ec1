"""The policy server's wire protocol, openpi's: what a `selvla serve` server and its clients send.

openpi's `WebsocketClientPolicy` (the `openpi-client` package) connects unchanged:

- a websocket connection; with an API key, the handshake carries `Authorization: Api-Key <key>`
  (the server answers 401 without it); `GET /healthz` answers 200 without a handshake;
- the server's first frame is the metadata, a msgpack map (views, horizon, fps, dims, preset,
  commit, ...);
- then one binary frame per request, one observation of ONE robot (no batch dimension) as a
  msgpack map of the dataset's feature names, answered by one binary frame: `actions` [H, A],
  `router_weights` [K-1] (nil without a router), `server_timing` {`infer_ms`, ...}, plus the
  sensor masks the policy used;
- an error is answered by a text frame (openpi's client raises it as `RuntimeError`).

NumPy arrays travel as openpi's msgpack-numpy encoding: a map {b"__ndarray__": True, b"data":
raw bytes, b"dtype": dtype.str, b"shape": shape}, and numpy scalars as {b"__npgeneric__": True,
b"data": item, b"dtype": dtype.str}. Only numeric and bool dtypes are decoded; an object, void
or complex dtype is refused, so a message can never make the server run code.

Owns the encoding, the keys of a reply and of the metadata, and the header of the API key.
Knows nothing of models, sockets or the simulator; the client (`selvla.eval.remote`) and the
server (`selvla.serve`) both build on it.
"""

import dataclasses
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from selvla.core.errors import InvalidValueError, SelvlaError

PROTOCOL = "selvla-openpi/1"
"""Named in the metadata; bumped when a request or reply changes meaning."""

# --- requests -------------------------------------------------------------------------------
NOISE = "noise"
"""Optional request key: float32 [H, A], the flow-matching noise to start from. A client that
sends it gets exactly the actions local inference gives from the same noise; without it the
server draws its own."""

# --- replies --------------------------------------------------------------------------------
ACTIONS = "actions"
"""float32 [H, A], raw units."""
ROUTER_WEIGHTS = "router_weights"
"""float32 [K-1] in the metadata's `routed_views` order, or nil for a policy without a router."""
SENSOR_MASK = "sensor_mask"
"""{view: bool}: whether each view reached the policy (False: absent, or masked by the
watchdog)."""
WATCHDOG = "watchdog"
"""{view: reason} for every view the sensor watchdog masked in this request (empty if none)."""
SERVER_TIMING = "server_timing"
"""{"infer_ms": forward pass, "queue_ms": wait for the model, "batch_size": rows in that forward
pass, "prev_total_ms": the previous request's receive-to-sent time (openpi's)}."""
INFER_MS, QUEUE_MS, BATCH_SIZE, PREV_TOTAL_MS = (
    "infer_ms",
    "queue_ms",
    "batch_size",
    "prev_total_ms",
)

# --- HTTP -----------------------------------------------------------------------------------
HEALTH_PATH = "/healthz"
AUTH_HEADER = "Authorization"
API_KEY_ENV = "SELVLA_API_KEY"
"""Environment variable read when `--api-key` is not given, by the server and the client."""


def auth_value(api_key: str) -> str:
    """The `Authorization` header value openpi's client sends for `api_key`."""
    return f"Api-Key {api_key}"


class ProtocolError(InvalidValueError):
    """A message that does not follow the protocol; its text is what the peer is told."""


class ServerError(SelvlaError):
    """The server could not be reached, refused the connection, or answered with an error."""


@dataclass(frozen=True)
class ServerMetadata:
    """The server's first frame: what a client must know to build a request.

    Attributes:
        views: every view the policy consumes, anchor included, in order.
        anchor_view: always required in a request; the other views may be absent (missing).
        routed_views: the order of `router_weights` in a reply.
        image_size: S of every image, uint8 [S, S, 3].
        horizon / action_dim: a reply's `actions` are float32 [horizon, action_dim].
        state_dim: `observation.state` is float [state_dim], raw units.
        fps: the control rate the policy was trained at.
        preset: the policy preset; run: the run folder's name; commit: the serving code's.
        privileged: the policy also reads `observation.privileged` (the skill ceiling only).
        previous_action: the policy also reads `observation.previous_action` float [A], the
            action executed at the previous step (the state at an episode's first step).
        max_message_bytes: larger frames close the connection (code 1009).
        watchdog: whether the server's sensor watchdog masks black, saturated, frozen views.
        max_batch: requests of several clients run in one forward pass, up to this many.
        noise_temperature: the scale of the noise the policy's sampler starts from when a
            request brings none (`PolicyConfig.noise_temperature`); a client that sends its own
            noise scales a standard normal draw by it to sample as the server would.
        protocol: `PROTOCOL`.
    """

    views: tuple[str, ...]
    anchor_view: str
    routed_views: tuple[str, ...]
    image_size: int
    horizon: int
    action_dim: int
    state_dim: int
    fps: int
    preset: str
    run: str
    commit: str
    privileged: bool
    previous_action: bool
    max_message_bytes: int
    watchdog: bool
    max_batch: int
    noise_temperature: float
    protocol: str = PROTOCOL

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self).items()}

    @classmethod
    def from_dict(cls, data: Any) -> "ServerMetadata":
        """Read a server's metadata; a `ServerError` if it is not a SelVLA server's."""
        fields = [f.name for f in dataclasses.fields(cls)]
        if not isinstance(data, dict) or data.get("protocol") != PROTOCOL:
            found = data.get("protocol") if isinstance(data, dict) else type(data).__name__
            raise ServerError(
                f"the server speaks {found!r}, not {PROTOCOL!r} (not a SelVLA server?)"
            )
        values = {k: data[k] for k in fields if k in data}
        missing = sorted(set(fields) - set(values))
        if missing:
            raise ServerError(f"the server's metadata lacks {missing}")
        for key in ("views", "routed_views"):
            values[key] = tuple(values[key])
        return cls(**values)


_ARRAY, _SCALAR = b"__ndarray__", b"__npgeneric__"
_DECODED_KINDS = "biuf"  # bool, signed, unsigned, float


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic) and obj.dtype.kind not in _DECODED_KINDS:
        raise ProtocolError(f"cannot send an array of dtype {obj.dtype} (numeric or bool only)")
    if isinstance(obj, np.ndarray):
        array = np.ascontiguousarray(obj)
        return {_ARRAY: True, b"data": array.tobytes(), b"dtype": array.dtype.str,
                b"shape": list(array.shape)}  # fmt: skip
    if isinstance(obj, np.generic):
        return {_SCALAR: True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _dtype(code: Any) -> np.dtype:
    try:
        dtype = np.dtype(code.decode() if isinstance(code, bytes) else str(code))
    except TypeError as error:
        raise ProtocolError(f"unknown array dtype {code!r}") from error
    if dtype.kind not in _DECODED_KINDS:
        raise ProtocolError(f"array dtype {dtype} refused (numeric or bool only)")
    return dtype


def _decode(obj: dict[Any, Any]) -> Any:
    if _ARRAY in obj:
        dtype = _dtype(obj.get(b"dtype"))
        shape = obj.get(b"shape")
        data = obj.get(b"data")
        if not isinstance(data, bytes) or not isinstance(shape, list | tuple):
            raise ProtocolError("malformed array: expected bytes data and a shape list")
        try:
            return np.ndarray(buffer=data, dtype=dtype, shape=tuple(shape))
        except (TypeError, ValueError) as error:
            raise ProtocolError(f"malformed array of shape {shape}: {error}") from error
    if _SCALAR in obj:
        return _dtype(obj.get(b"dtype")).type(obj.get(b"data"))
    return obj


def pack(obj: Any) -> bytes:
    """msgpack bytes of `obj` (maps, lists, strings, numbers, NumPy arrays and scalars)."""
    return msgpack.packb(obj, default=_encode)


def unpack(data: bytes) -> Any:
    """The object `pack` made. Arrays come back read-only, as views of `data`.

    Raises `ProtocolError` for bytes that are not such a message.
    """
    try:
        return msgpack.unpackb(data, object_hook=_decode)
    except ProtocolError:
        raise
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError,
            msgpack.StackError) as error:  # fmt: skip
        raise ProtocolError(f"not a msgpack message: {error}") from error
