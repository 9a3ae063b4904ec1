"""The simulator's scripted experts as a collection `Expert`, reusing one env per task.

Building the MuJoCo work cell and its renderers costs ~0.2 s per episode; reusing the env of the
current task keeps that out of every episode (the same seed still gives the same episode). This
is the one place the data part touches `selvla.sim`, and only through its public API.
"""

from collections.abc import Sequence
from typing import Any

from selvla.core.constants import VIEWS
from selvla.core.episode import Episode
from selvla.sim import make_env, run_expert


class SimExpert:
    """`expert(task, seed, image_size=64, views=...) -> Episode` over `selvla.sim.run_expert`."""

    def __init__(self) -> None:
        self._env: Any = None
        self._key: tuple[Any, ...] | None = None

    def __call__(
        self, task: str, seed: int, image_size: int = 64, views: Sequence[str] = VIEWS
    ) -> Episode:
        views = tuple(views)
        key = (task, image_size, views)
        if key != self._key:
            self.close()
            self._env = make_env(task, image_size=image_size, views=views).unwrapped
            self._key = key
        return run_expert(task, seed, env=self._env)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env, self._key = None, None
