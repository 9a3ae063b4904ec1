"""The simulator's scripted experts as a collection `Expert`, reusing one env per task.

Building the MuJoCo work cell and its renderers costs ~0.2 s per episode; reusing the env of the
current task keeps that out of every episode (the same seed still gives the same episode). This
is the one place the data part touches `selvla.sim`, and only through its public API.

DART-style collection (`action_noise` > 0): the executed joint targets are perturbed by
N(0, σ²) in normalised action units, one unit of a joint being its action quantile scale over
the expert's own demonstrations, floored as the normaliser floors it; the recorded labels stay
the expert's clean actions. Each episode's noise is seeded by its layout seed.

Recovery demonstrations (`early_close` > 0): the gripper closes too early above some grasps
(`selvla.sim.EarlyClose`) and the recovering expert, which labels every step, shows the way
out; also seeded by the layout seed.

Settled grasps (`grasp_settle` > 0): the expert stands still at every grasp pose, the gripper
open, for that many control steps before it closes (`selvla.sim.expert.ScriptedExpert`).
"""

from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from selvla.core.constants import VIEWS
from selvla.core.episode import Episode
from selvla.data.normalizer import JOINT_FLOOR_RAD
from selvla.sim import EarlyClose, JointNoise, WorkCellEnv, action_scale, make_env, run_expert

DART_STREAM = 0xDA27
"""Second word of each episode's noise seed `[seed, DART_STREAM]`, apart from other streams."""

EARLY_CLOSE_STREAM = 0xEC
"""Second word of each episode's early-close seed `[seed, EARLY_CLOSE_STREAM]`."""


class SimExpert:
    """`expert(task, seed, image_size=64, views=..., action_noise=0.0, early_close=0.0,
    grasp_settle=0) -> Episode` over `selvla.sim.run_expert`; at most one of `action_noise` and
    `early_close`."""

    def __init__(self) -> None:
        self._env: Any = None
        self._key: tuple[Any, ...] | None = None
        self._scales: dict[str, np.ndarray] = {}

    def __call__(
        self,
        task: str,
        seed: int,
        image_size: int = 64,
        views: Sequence[str] = VIEWS,
        action_noise: float = 0.0,
        early_close: float = 0.0,
        grasp_settle: int = 0,
    ) -> Episode:
        views = tuple(views)
        # Recovery needs the expert that reads the world; clean and DART episodes are the
        # scripted expert's (the recovering one acts the same on them, only slower to run).
        kind = "recovering" if early_close else "scripted"
        key = (task, image_size, views, kind, grasp_settle)
        if key != self._key:
            self.close()
            self._env = make_env(
                task, image_size=image_size, views=views, expert=kind, grasp_settle=grasp_settle
            ).unwrapped
            self._key = key
        noise, actor = None, None
        if action_noise > 0:
            rng = np.random.default_rng([int(seed), DART_STREAM])
            noise = JointNoise(action_noise, self.joint_unit(task), rng)
        if early_close > 0:
            rng = np.random.default_rng([int(seed), EARLY_CLOSE_STREAM])
            actor = EarlyClose(self._env, early_close, rng)
        return run_expert(task, seed, env=self._env, action_noise=noise, actor=actor)

    def __getstate__(self) -> dict[str, Any]:
        """Pickles without its env (each `ExpertPool` worker builds its own)."""
        return {**self.__dict__, "_env": None, "_key": None}

    def joint_unit(self, task: str) -> np.ndarray:
        """float64[6]: one normalised unit of each joint target of `task` (rad), computed once."""
        if task not in self._scales:
            env = cast(WorkCellEnv, make_env(task, views=()).unwrapped)
            try:
                self._scales[task] = action_scale(env, floor=JOINT_FLOOR_RAD)
            finally:
                env.close()
        return self._scales[task]

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env, self._key = None, None
