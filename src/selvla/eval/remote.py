"""A policy server's client, and closed-loop evaluation through it (`selvla eval --server URL`).

`PolicyClient` is one websocket connection speaking `selvla.eval.protocol` (openpi's protocol;
openpi's own `WebsocketClientPolicy` is interchangeable with it for `infer`). `RemotePolicy`
makes a client an `InferencePolicy`, so the evaluator runs a remote policy exactly as a local
one: it draws each chunk's flow-matching noise [B, H, A] from the global RNG and scales it by
the server's `noise_temperature`, as local inference does, and sends it with the request, so
with the same seed remote and local evaluation execute the same actions. A view whose mask is
False is left out of the request (the protocol's "missing sensor").

Knows nothing of models; the simulator only through the evaluator.
"""

from collections.abc import Mapping
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
import torch
import websockets
from websockets.sync.client import ClientConnection, connect

from selvla.core.constants import (
    OBS_PREVIOUS_ACTION,
    OBS_PRIVILEGED,
    OBS_STATE,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.errors import check_name
from selvla.eval import protocol
from selvla.eval.protocol import ServerError, ServerMetadata
from selvla.eval.rollout import RolloutConfig


class PolicyClient:
    """One connection to a policy server; `infer(obs)` sends one observation, returns the reply.

    Raises `ServerError` when the server cannot be reached, refuses the API key (401), is not a
    SelVLA server, or answers a request with an error.
    """

    def __init__(self, url: str, api_key: str | None = None, timeout: float = 30.0) -> None:
        self.url, self.timeout = url, timeout
        headers = {protocol.AUTH_HEADER: protocol.auth_value(api_key)} if api_key else None
        self._stack = ExitStack()
        try:
            opening = connect(
                url, compression=None, max_size=None, additional_headers=headers,
                open_timeout=timeout,
            )  # fmt: skip
            self._ws: ClientConnection = self._stack.enter_context(opening)
        except websockets.InvalidStatus as error:
            status = error.response.status_code
            why = "missing or wrong API key" if status == 401 else error.response.reason_phrase
            raise ServerError(f"{url} refused the connection: HTTP {status} ({why})") from error
        except (OSError, TimeoutError, websockets.InvalidURI, websockets.InvalidHandshake) as error:
            raise ServerError(f"cannot connect to {url}: {error}") from error
        first = self._recv()
        if isinstance(first, str):
            raise ServerError(f"{url} answered: {first}")
        self.metadata = ServerMetadata.from_dict(protocol.unpack(first))

    def _recv(self) -> bytes | str:
        try:
            return self._ws.recv(timeout=self.timeout)
        except (TimeoutError, websockets.ConnectionClosed) as error:
            raise ServerError(f"{self.url}: no answer ({error})") from error

    def send(self, obs: Mapping[str, Any]) -> None:
        self._ws.send(protocol.pack(dict(obs)))

    def receive(self) -> dict[str, Any]:
        reply = self._recv()
        if isinstance(reply, str):
            raise ServerError(f"{self.url} answered: {reply}")
        return protocol.unpack(reply)

    def infer(self, obs: Mapping[str, Any]) -> dict[str, Any]:
        self.send(obs)
        return self.receive()

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> "PolicyClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def row_request(
    obs: Mapping[str, Any], row: int, meta: ServerMetadata, noise: np.ndarray | None
) -> dict[str, Any]:
    """Row `row` of a batch of the data contract as one request (views whose mask is False left
    out, `noise` [H, A] attached when given)."""
    request: dict[str, Any] = {}
    for view in meta.views:
        mask = obs.get(image_mask_key(view))
        if mask is None or bool(mask[row]):
            request[image_key(view)] = np.asarray(obs[image_key(view)][row], dtype=np.uint8)
    request[OBS_STATE] = np.asarray(obs[OBS_STATE][row], dtype=np.float32)
    request[TASK] = str(obs[TASK][row])
    if meta.privileged and OBS_PRIVILEGED in obs:
        request[OBS_PRIVILEGED] = np.asarray(obs[OBS_PRIVILEGED][row], dtype=np.float32)
    if meta.previous_action and OBS_PREVIOUS_ACTION in obs:
        request[OBS_PREVIOUS_ACTION] = np.asarray(obs[OBS_PREVIOUS_ACTION][row], np.float32)
    if noise is not None:
        request[protocol.NOISE] = np.asarray(noise, dtype=np.float32)
    return request


class RemotePolicy:
    """A `ConfiguredPolicy` whose chunks a policy server computes, one request per batch row."""

    def __init__(self, client: PolicyClient) -> None:
        self.client = client
        self.last_replies: list[dict[str, Any]] = []
        """The server's replies to the latest chunk (timing, sensor masks, watchdog flags)."""

    @property
    def config(self) -> ServerMetadata:
        return self.client.metadata

    def reset(self) -> None:
        """The server keeps no state between chunks either."""

    def _receive(self, count: int) -> list[dict[str, Any]]:
        """`count` replies; every one is read before an error is raised, so that the next
        chunk's replies are not taken for this one's."""
        replies, errors = [], []
        for _ in range(count):
            try:
                replies.append(self.client.receive())
            except ServerError as error:
                errors.append(error)
        if errors:
            raise errors[0]
        return replies

    def predict_action_chunk(
        self, obs: Mapping[str, Any]
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        meta = self.client.metadata
        size = len(obs[OBS_STATE])
        # The same draw local inference makes (`Policy.predict_action_chunk`, noise=None).
        drawn = torch.randn((size, meta.horizon, meta.action_dim)) * meta.noise_temperature
        noise = drawn.numpy()
        for row in range(size):  # all sent first: the server reads the next while it computes
            self.client.send(row_request(obs, row, meta, noise[row]))
        self.last_replies = self._receive(size)
        actions = np.stack([np.asarray(r[protocol.ACTIONS]) for r in self.last_replies])
        weights = [r.get(protocol.ROUTER_WEIGHTS) for r in self.last_replies]
        chunk = torch.from_numpy(actions.astype(np.float32))
        if any(w is None for w in weights):
            return chunk, None
        return chunk, torch.from_numpy(
            np.stack([np.asarray(w) for w in weights]).astype(np.float32)
        )


def _check_run(run: Path, config: RolloutConfig, privileged: bool) -> dict[str, Any]:
    """The served run's record, checked as local evaluation checks it (unseen seeds, the
    privileged signal it trained on)."""
    from selvla.eval.evaluator import check_privileged_signal, check_unseen_seeds
    from selvla.train.run_folder import read_run

    record = read_run(run)
    check_unseen_seeds(run, record, config)
    check_privileged_signal(run, record, privileged)
    return record


def evaluate_remote(
    url: str,
    tasks: tuple[str, ...] | str = "all",
    *,
    out_dir: str | Path,
    api_key: str | None = None,
    run_dir: str | Path | None = None,
    progress: bool = True,
    **rollout: Any,
) -> dict[str, Any]:
    """`evaluate_run`, with the policy behind a server: the same rollouts, files and results.

    The server's metadata gives the views and image size; with `run_dir` (the run it serves),
    evaluation seeds that were its training seeds are refused as in local evaluation.
    """
    from selvla.eval.evaluator import Evaluator
    from selvla.sim import TASK_NAMES

    names = TASK_NAMES if tasks == "all" else ((tasks,) if isinstance(tasks, str) else tasks)
    names = tuple(check_name("task", t, TASK_NAMES) for t in names)
    with PolicyClient(url, api_key) as client:
        meta = client.metadata
        config = RolloutConfig(image_size=meta.image_size, views=meta.views, **rollout)
        record = {} if run_dir is None else _check_run(Path(run_dir), config, meta.privileged)
        info = {"server": url, "server_metadata": meta.to_dict(), "run": str(run_dir or "")}
        if record:
            info["train"] = record["train"]
        evaluator = Evaluator(names, config, Path(out_dir), progress)
        return evaluator.run(RemotePolicy(client), meta=info)
