"""An expert's episodes run in worker processes and handed back in seed order.

Collection is bound by the simulator (physics and rendering take one core per env), so running
the expert in `workers` processes collects about `workers` times as fast. Each worker gets its
own copy of the expert, pickled to it (a `SimExpert` pickles without its env and builds one in
the worker), under the forkserver start method, so no MuJoCo or EGL state crosses a fork. The
episodes come back in the order of their seeds whatever order the workers finish them in, so a
dataset collected with any number of workers holds the same episodes.
"""

import itertools
import multiprocessing
from collections import deque
from collections.abc import Callable, Generator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from selvla.core.episode import Episode
from selvla.core.errors import InvalidValueError

Expert = Callable[..., Episode]
"""`expert(task, seed, image_size=..., views=..., action_noise=..., early_close=...,
grasp_settle=...) -> Episode`,
e.g. `selvla.data.sim_expert.SimExpert()`."""

_worker_expert: Expert | None = None
"""The expert of this worker process (set by `_start_worker`)."""


def _start_worker(expert: Expert) -> None:
    global _worker_expert
    _worker_expert = expert


def _run(task: str, seed: int, kwargs: dict[str, Any]) -> Episode:
    assert _worker_expert is not None, "the pool's initializer sets the worker's expert"
    return _worker_expert(task, seed, **kwargs)


class ExpertPool:
    """`pool.episodes(task, first_seed, **kwargs)` → (seed, `expert(task, seed, **kwargs)`) for
    seeds counting up from `first_seed`, in seed order.

    With `workers` 1 the expert runs in this process, one seed when asked; with more it must be
    picklable, and up to `workers` seeds run ahead of the consumer (those still pending when it
    stops asking are cancelled, or finish and are dropped). Use as a context manager.
    """

    def __init__(self, expert: Expert, workers: int = 1) -> None:
        if workers < 1:
            raise InvalidValueError(f"collection workers must be ≥ 1, got {workers}")
        self.expert = expert
        self.workers = workers
        self._pool = (
            None
            if workers == 1
            else ProcessPoolExecutor(
                workers,
                mp_context=multiprocessing.get_context("forkserver"),
                initializer=_start_worker,
                initargs=(expert,),
            )
        )

    def episodes(
        self, task: str, first_seed: int, **kwargs: Any
    ) -> Generator[tuple[int, Episode], None, None]:
        seeds = itertools.count(first_seed)
        pool = self._pool
        if pool is None:
            yield from ((seed, self.expert(task, seed, **kwargs)) for seed in seeds)
            return
        pending: deque[tuple[int, Future[Episode]]] = deque()
        try:
            while True:
                while len(pending) < self.workers:
                    seed = next(seeds)
                    pending.append((seed, pool.submit(_run, task, seed, kwargs)))
                seed, future = pending.popleft()
                yield seed, future.result()
        finally:
            for _, future in pending:
                future.cancel()

    def close(self) -> None:
        """Stop the workers (the in-process expert is the caller's to close)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> "ExpertPool":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
