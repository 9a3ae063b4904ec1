"""The server's one path to the model: a queue of requests, run one forward pass at a time.

Every connection awaits its own requests; the model runs in one worker thread, so the event
loop keeps accepting, reading and answering other clients while it computes, and two forward
passes never share the CPU. With `max_batch` > 1, the requests waiting when the worker becomes
free (up to `max_batch`, of any clients) run as one batch: one forward pass instead of several,
which pays when a pass costs less than proportionally more rows (`selvla bench serve` measures
it). With a `window_ms`, the worker also waits up to that long for the requests of the other
connected clients before a batched pass (never with one client connected): clients answered by
one pass send their next request a few milliseconds later, and without the wait they fall into
two groups that alternate, each waiting for the other's pass.
Batched rows are computed with other rows beside them, which may change their last bits; with
`max_batch` = 1 a request's actions are exactly local inference's.

Knows nothing of sockets or of the protocol's encoding.
"""

import asyncio
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from selvla.core.constants import TASK
from selvla.model.policy import LoadedPolicy
from selvla.serve.request import Request


@dataclass
class Result:
    """What one request gets back: actions [H, A] and router weights [K-1] (or None), as
    NumPy arrays, and the timing of the forward pass it ran in."""

    actions: np.ndarray
    weights: np.ndarray | None
    infer_ms: float
    queue_ms: float
    batch_size: int


def collate(requests: list[Request]) -> tuple[dict[str, Any], torch.Tensor | None]:
    """One batch of the data contract from B one-row requests, and noise [B, H, A] (None when
    no request brought noise; rows without noise get fresh draws from the global RNG)."""
    first = requests[0].batch
    batch: dict[str, Any] = {
        key: torch.cat([r.batch[key] for r in requests]) for key in first if key != TASK
    }
    batch[TASK] = [prompt for r in requests for prompt in r.batch[TASK]]
    given = [r.noise for r in requests]
    if all(n is None for n in given):
        return batch, None
    shape = next(n for n in given if n is not None).shape[1:]
    return batch, torch.cat([torch.randn(1, *shape) if n is None else n for n in given])


@dataclass
class _Pending:
    request: Request
    future: "asyncio.Future[Result]"
    queued: float


class InferenceQueue:
    """Runs `policy` on queued requests in one worker thread, `max_batch` rows at most."""

    def __init__(
        self,
        policy: LoadedPolicy,
        max_batch: int = 1,
        window_ms: float = 0.0,
        clients: Callable[[], int] | None = None,
    ) -> None:
        self.policy = policy
        self.max_batch = max_batch
        self.window_s = window_ms / 1000
        self.clients = clients or (lambda: max_batch)
        """How many clients are connected: more requests than that are not waited for."""
        self._queue: asyncio.Queue[_Pending] = asyncio.Queue()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="selvla-infer")
        self.batches = 0
        """Forward passes run so far."""

    async def infer(self, request: Request) -> Result:
        """The result of `request`, once its forward pass has run; raises what that raised."""
        future: asyncio.Future[Result] = asyncio.get_running_loop().create_future()
        await self._queue.put(_Pending(request, future, time.perf_counter()))
        return await future

    async def run(self) -> None:
        """The worker: forever take what is queued (up to `max_batch`), run it, answer it."""
        loop = asyncio.get_running_loop()
        while True:
            pending = await self._take()
            started = time.perf_counter()
            try:
                actions, weights = await loop.run_in_executor(
                    self._executor, self._forward, pending
                )
            except Exception as error:  # every request of the batch learns why
                for p in pending:
                    if not p.future.done():
                        p.future.set_exception(error)
                continue
            infer_ms = 1000 * (time.perf_counter() - started)
            for row, p in enumerate(pending):
                if p.future.done():  # its client went away
                    continue
                p.future.set_result(
                    Result(
                        actions=actions[row],
                        weights=None if weights is None else weights[row],
                        infer_ms=infer_ms,
                        queue_ms=1000 * (started - p.queued),
                        batch_size=len(pending),
                    )
                )

    async def _take(self) -> list[_Pending]:
        """The next batch: the first request, those already waiting, and those arriving within
        the window while fewer than the connected clients' have come, up to `max_batch`."""
        pending = [await self._queue.get()]
        deadline = time.perf_counter() + self.window_s
        while len(pending) < self.max_batch:
            if not self._queue.empty():
                pending.append(self._queue.get_nowait())
                continue
            left = deadline - time.perf_counter()
            if len(pending) >= self.clients():
                break
            if left <= 0:
                break
            try:
                pending.append(await asyncio.wait_for(self._queue.get(), timeout=left))
            except TimeoutError:
                break
        return pending

    def _forward(self, pending: list[_Pending]) -> tuple[np.ndarray, np.ndarray | None]:
        batch, noise = collate([p.request for p in pending])
        self.batches += 1
        with torch.inference_mode():
            actions, weights = self.policy.predict_action_chunk(batch, noise=noise)
        out = actions.cpu().numpy().astype(np.float32)
        return out, None if weights is None else weights.cpu().numpy().astype(np.float32)

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
