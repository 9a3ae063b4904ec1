"""The websocket policy server, speaking openpi's protocol (`selvla.eval.protocol`).

Owns the connections: the handshake (health check, API key, connection cap), the metadata
frame, and per connection a loop of request → checked batch row → sensor watchdog → the shared
`InferenceQueue` → reply. A request that fails its checks is answered with a text frame naming
the problem, and the connection goes on; an unexpected error closes that connection (code 1011,
openpi's behaviour) and nothing else. The server runs on one asyncio loop; the model runs in
one worker thread, so a slow or dead client never blocks another: each connection waits only
for its own frames, and websockets' keep-alive pings close a dead one.

Security: binds 127.0.0.1 unless told otherwise; with an API key every handshake without
`Authorization: Api-Key <key>` is answered 401 before any model work; frames over
`max_message_bytes` close the connection (1009) before they are parsed.

Knows the policy only through `predict_action_chunk` and its `config` (`selvla.model.policy.
LoadedPolicy`: SelVLA's own or a routed pi0).
"""

import asyncio
import hmac
import http
import logging
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import websockets
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.frames import CloseCode
from websockets.http11 import Request as HttpRequest
from websockets.http11 import Response

from selvla.core.constants import FPS, image_mask_key
from selvla.core.errors import InvalidValueError
from selvla.eval import protocol
from selvla.eval.protocol import ServerMetadata
from selvla.eval.watchdog import (
    SensorWatchdog,
    WatchdogConfig,
    check_watchdog_on,
    parse_frozen_after,
)
from selvla.model.policy import LoadedPolicy, encoded_image_size
from selvla.serve.batcher import InferenceQueue, Result
from selvla.serve.request import parse_request

log = logging.getLogger("selvla.serve")


@dataclass(frozen=True)
class ServeSettings:
    """How the server listens and what it accepts.

    Attributes:
        host: the address to bind; 127.0.0.1 (this machine only) unless set on purpose.
        port: the port; 0 picks a free one (tests, benchmarks).
        api_key: when set, the handshake must carry `Authorization: Api-Key <key>`.
        max_message_bytes: larger frames close the connection; 0 = twice the largest valid
            observation of the served policy plus 64 KiB.
        max_clients: connections beyond it are refused at the handshake (503).
        max_batch: requests that wait together run as one forward pass, up to this many.
        batch_window_ms: with max_batch > 1, wait this long for more requests before a pass.
        watchdog: mask black, saturated and frozen views of every connection's stream.
        frozen_after: the watchdog's per-view counts of repeated frames that make a view
            frozen, as `VIEW=N` strings (`selvla.eval.watchdog.parse_frozen_after`), checked
            against the served policy's views when the server is built.
    """

    host: str = "127.0.0.1"
    port: int = 8000
    api_key: str | None = None
    max_message_bytes: int = 0
    max_clients: int = 32
    max_batch: int = 1
    batch_window_ms: float = 0.0
    watchdog: bool = True
    frozen_after: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise InvalidValueError(f"port {self.port}: expected 0..65535")
        if self.max_message_bytes < 0 or self.max_clients < 1 or self.max_batch < 1:
            raise InvalidValueError("max_message_bytes >= 0, max_clients and max_batch >= 1")
        if not 0 <= self.batch_window_ms <= 1000:
            raise InvalidValueError(f"batch_window_ms={self.batch_window_ms}: expected 0..1000")
        if self.api_key is not None and not self.api_key.strip():
            raise InvalidValueError("an empty API key protects nothing; omit it instead")
        check_watchdog_on(self.frozen_after, self.watchdog)


def message_limit(policy: LoadedPolicy, settings: ServeSettings, image_size: int) -> int:
    """The frame size limit: the setting, or twice the largest valid request (views of side
    `image_size`) plus 64 KiB."""
    if settings.max_message_bytes:
        return settings.max_message_bytes
    cfg = policy.config
    s = image_size
    largest = len(cfg.views) * s * s * 3 + 4 * (cfg.horizon * cfg.action_dim + cfg.state_dim)
    return 2 * largest + 64 * 1024


def server_metadata(
    policy: LoadedPolicy,
    settings: ServeSettings,
    *,
    image_size: int | None = None,
    run: str = "",
    commit: str = "unknown",
) -> ServerMetadata:
    """What the server sends each client first. `image_size`: the side of a request's images,
    the one the policy was trained at; by default the side SelVLA's policy encodes (a routed
    pi0 resizes any image, so its run's size must be given: `run_image_size`)."""
    size = image_size or encoded_image_size(policy)
    if size is None:
        raise InvalidValueError(
            f"a {policy.config.name} policy resizes any image: give the image size its run was "
            "trained at (image_size=)"
        )
    cfg = policy.config
    return ServerMetadata(
        views=tuple(cfg.views), anchor_view=cfg.anchor_view, routed_views=tuple(cfg.routed_views),
        image_size=size, horizon=cfg.horizon, action_dim=cfg.action_dim,
        state_dim=cfg.state_dim, fps=FPS, preset=cfg.name, run=run, commit=commit,
        privileged=cfg.privileged, previous_action=cfg.previous_action,
        max_message_bytes=message_limit(policy, settings, size),
        watchdog=settings.watchdog, max_batch=settings.max_batch,
        noise_temperature=getattr(cfg, "noise_temperature", 1.0),  # a routed pi0 has none: 1
    )  # fmt: skip


def _reply(result: Result, request_masks: dict[str, bool], flags: dict[str, str]) -> dict[str, Any]:
    return {
        protocol.ACTIONS: result.actions,
        protocol.ROUTER_WEIGHTS: result.weights,
        protocol.SENSOR_MASK: request_masks,
        protocol.WATCHDOG: flags,
        protocol.SERVER_TIMING: {
            protocol.INFER_MS: result.infer_ms,
            protocol.QUEUE_MS: result.queue_ms,
            protocol.BATCH_SIZE: result.batch_size,
        },
    }


class PolicyServer:
    """Serves `policy` to any number of clients; `serve_forever()` or `running()` (a thread)."""

    def __init__(
        self, policy: LoadedPolicy, settings: ServeSettings, metadata: ServerMetadata
    ) -> None:
        self.policy = policy.eval()
        self.settings = settings
        self.metadata = metadata
        self._metadata_frame = protocol.pack(metadata.to_dict())
        self._watchdog_config = WatchdogConfig(
            view_frozen_after=parse_frozen_after(settings.frozen_after, metadata.views)
        )
        self.connections = 0
        self.requests = 0
        self.queue: InferenceQueue | None = None

    # ---- handshake -------------------------------------------------------------------------

    def _process_request(
        self, connection: ServerConnection, request: HttpRequest
    ) -> Response | None:
        """Answer the health check and refuse a handshake before the websocket opens."""
        if request.path == protocol.HEALTH_PATH:
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        key = self.settings.api_key
        sent = request.headers.get(protocol.AUTH_HEADER, "")
        # compare_digest: the time taken must not tell how much of the key was right.
        if key is not None and not hmac.compare_digest(
            sent.encode(), protocol.auth_value(key).encode()
        ):
            log.warning("refused %s: missing or wrong API key", connection.remote_address)
            return connection.respond(
                http.HTTPStatus.UNAUTHORIZED, "missing or wrong API key (Authorization: Api-Key)\n"
            )
        if self.connections >= self.settings.max_clients:
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE, "too many clients\n")
        return None

    # ---- one connection --------------------------------------------------------------------

    async def _handler(self, connection: ServerConnection) -> None:
        self.connections += 1
        watchdog = (
            SensorWatchdog(self.metadata.views, self._watchdog_config)
            if self.settings.watchdog
            else None
        )
        log.info("client %s connected", connection.remote_address)
        try:
            await connection.send(self._metadata_frame)
            previous_ms: float | None = None
            async for message in connection:
                started = time.perf_counter()
                reply = await self._answer(connection, message, watchdog)
                if reply is None:
                    continue
                if previous_ms is not None:
                    reply[protocol.SERVER_TIMING][protocol.PREV_TOTAL_MS] = previous_ms
                await connection.send(protocol.pack(reply))
                previous_ms = 1000 * (time.perf_counter() - started)
        except websockets.ConnectionClosed:
            pass
        finally:
            self.connections -= 1
            log.info("client %s gone", connection.remote_address)

    async def _answer(
        self, connection: ServerConnection, message: Any, watchdog: SensorWatchdog | None
    ) -> dict[str, Any] | None:
        """The reply to one frame, or None when the frame was answered with an error."""
        try:
            if isinstance(message, str):
                raise protocol.ProtocolError("expected a binary msgpack frame, got a text frame")
            request = parse_request(protocol.unpack(message), self.metadata)
            flags = watchdog.apply(request.batch, [0])[0] if watchdog is not None else {}
            result = await self._queue().infer(request)
        except InvalidValueError as error:
            await connection.send(f"selvla serve: invalid request: {error}")
            return None
        except Exception as error:  # a bug or a failed forward pass: this connection only
            log.exception("request from %s failed", connection.remote_address)
            await connection.send(f"selvla serve: internal error: {type(error).__name__}: {error}")
            await connection.close(CloseCode.INTERNAL_ERROR, "internal error; see previous frame")
            return None
        self.requests += 1
        masks = {v: bool(request.batch[image_mask_key(v)][0]) for v in self.metadata.views}
        return _reply(result, masks, flags)

    def _queue(self) -> InferenceQueue:
        assert self.queue is not None, "the server is not running"
        return self.queue

    # ---- running ---------------------------------------------------------------------------

    async def serve(
        self, ready: "Future[int] | None" = None, stop: asyncio.Event | None = None
    ) -> None:
        """Listen until `stop` is set (forever without it); `ready` gets the bound port, or the
        error that kept the server from listening."""
        window = self.settings.batch_window_ms if self.settings.max_batch > 1 else 0.0
        self.queue = InferenceQueue(
            self.policy, self.settings.max_batch, window, clients=lambda: self.connections
        )
        worker = asyncio.create_task(self.queue.run())
        try:
            async with serve(
                self._handler, self.settings.host, self.settings.port, compression=None,
                max_size=self.metadata.max_message_bytes, process_request=self._process_request,
                ping_interval=20, ping_timeout=20, open_timeout=10, close_timeout=5,
            ) as server:  # fmt: skip
                if ready is not None:
                    ready.set_result(bound_port(server))
                log.info("serving %s on port %d", self.metadata.preset, bound_port(server))
                await (stop.wait() if stop is not None else server.serve_forever())
        except BaseException as error:
            if ready is not None and not ready.done():
                ready.set_exception(error)
            raise
        finally:
            worker.cancel()
            self.queue.close()

    def serve_forever(self) -> None:
        asyncio.run(self.serve())

    @contextmanager
    def running(self) -> Iterator[str]:
        """Serve from a background thread; yields the URL (`ws://host:port`)."""
        loop = asyncio.new_event_loop()
        stop = asyncio.Event()
        ready: Future[int] = Future()
        thread = threading.Thread(
            target=loop.run_until_complete, args=(self.serve(ready, stop),), daemon=True
        )
        thread.start()
        port = ready.result(timeout=60)
        try:
            yield f"ws://{self.settings.host}:{port}"
        finally:
            loop.call_soon_threadsafe(stop.set)
            thread.join(timeout=30)
            loop.close()


def bound_port(server: Server) -> int:
    return int(next(iter(server.sockets)).getsockname()[1])
