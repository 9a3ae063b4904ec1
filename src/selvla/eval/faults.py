"""Sensor faults injected into an env's observations, as `selvla eval --fault VIEW:KIND[@SECONDS]`.

A fault starts at a time into the episode (`@SECONDS`; without it, at a time drawn uniformly
in [0, `RANDOM_ONSET_S`) from the episode's seed) and lasts to the episode's end. Kinds:

- `dropped`: the sensor reports missing (its mask is False; its pixels are zeros);
- `blackout`: zeros arrive as if valid (the mask stays True);
- `frozen`: the last frame before the onset repeats;
- `noise`: heavy pixel noise (Gaussian, σ = `NOISE_SIGMA` 8-bit levels, clipped) on every frame;
- `slow`: not a failure but a sensor slower than the control loop, which a watchdog must not
  take for one: a new frame at `SLOW_RATE_HZ` and the last one repeated in between (a 9 Hz
  thermal camera read at 15 Hz repeats 6 frames in 15, never twice in a row).

Owns the spec, its parsing, and a Gymnasium wrapper that applies faults to
`obs[ENV_OBS_PIXELS]` and adds `obs[ENV_OBS_SENSOR_PRESENT]` ({view: 0 or 1}), which the rollout
reads as the image masks. Everything random comes from the seed of the episode, so a rerun
repeats the faults. Knows nothing of policies or of the watchdog.
"""

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from selvla.core.constants import ENV_OBS_PIXELS, FPS, VIEWS
from selvla.core.errors import InvalidValueError, check_name

FAULT_KINDS = ("dropped", "blackout", "frozen", "noise", "slow")
RANDOM_ONSET_S = 5.0
"""A fault without `@SECONDS` starts uniformly at random in [0, this) seconds."""
NOISE_SIGMA = 64.0
"""Standard deviation of the `noise` fault, in 8-bit levels (a quarter of the range)."""
SLOW_RATE_HZ = 9
"""Frame rate of the `slow` sensor: a thermal camera whose export is limited to under 9 Hz."""
ENV_OBS_SENSOR_PRESENT = "sensor_present"
"""Observation key the wrapper adds: {view: 0 or 1}, 0 = the sensor reports missing."""


@dataclass(frozen=True)
class SensorFault:
    """One sensor fault: `view` fails as `kind` from `onset` seconds (None: at random)."""

    view: str
    kind: str
    onset: float | None = None

    def __post_init__(self) -> None:
        check_name("view", self.view, VIEWS)
        check_name("fault kind", self.kind, FAULT_KINDS)
        if self.onset is not None and not (np.isfinite(self.onset) and self.onset >= 0):
            raise InvalidValueError(f"fault onset {self.onset!r}: expected seconds >= 0")

    def __str__(self) -> str:
        return f"{self.view}:{self.kind}" + ("" if self.onset is None else f"@{self.onset:g}")


def parse_fault(text: str) -> SensorFault:
    """`VIEW:KIND[@SECONDS]` → SensorFault; `thermal:frozen@2.5`, `tactile:dropped`."""
    view, sep, rest = str(text).partition(":")
    kind, at, seconds = rest.partition("@")
    if not sep or not kind or (at and not seconds):
        raise InvalidValueError(
            f"fault {text!r}: expected VIEW:KIND[@SECONDS], e.g. thermal:blackout@2 "
            f"(kinds: {', '.join(FAULT_KINDS)})"
        )
    try:
        onset = float(seconds) if at else None
    except ValueError as error:
        raise InvalidValueError(f"fault {text!r}: onset {seconds!r} is not a number") from error
    return SensorFault(view.strip(), kind.strip(), onset)


class FaultyEnv(gym.Wrapper):
    """Applies `faults` to the pixels of every observation of `env` (any env whose observations
    hold `ENV_OBS_PIXELS` {view: uint8 [S, S, 3]})."""

    def __init__(self, env: gym.Env, faults: tuple[SensorFault, ...]) -> None:
        super().__init__(env)
        space = env.observation_space
        assert isinstance(space, gym.spaces.Dict)
        pixels = space[ENV_OBS_PIXELS]
        assert isinstance(pixels, gym.spaces.Dict)
        self.views = tuple(pixels.keys())
        for fault in faults:
            if fault.view not in self.views:
                check_name("faulty view (one the env renders)", fault.view, self.views)
        self.faults = faults
        present = gym.spaces.Dict({view: gym.spaces.Discrete(2) for view in self.views})
        self.observation_space = gym.spaces.Dict({**space.spaces, ENV_OBS_SENSOR_PRESENT: present})
        self._rng = np.random.default_rng(0)
        self._onsets: list[float] = []
        self._frozen: dict[str, np.ndarray] = {}
        self._last: dict[str, np.ndarray] = {}
        self._held: dict[str, tuple[int, np.ndarray]] = {}
        self._started: dict[str, int] = {}
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        # Its own stream, so the faults never change the env's layout or sensor noise.
        self._rng = np.random.default_rng([0xFA017, 0 if seed is None else seed])
        self._onsets = [
            float(self._rng.uniform(0, RANDOM_ONSET_S)) if f.onset is None else f.onset
            for f in self.faults
        ]
        self._frozen, self._last, self._held, self._started, self._steps = {}, {}, {}, {}, 0
        return self._apply(obs), info

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        return self._apply(obs), reward, terminated, truncated, info

    def _apply(self, obs: dict[str, Any]) -> dict[str, Any]:
        seconds = self._steps / FPS
        pixels = dict(obs[ENV_OBS_PIXELS])
        present = dict.fromkeys(self.views, 1)
        for fault, onset in zip(self.faults, self._onsets, strict=True):
            view = fault.view
            if seconds < onset:
                continue
            frame: np.ndarray = pixels[view]
            if fault.kind in ("dropped", "blackout"):
                pixels[view] = np.zeros_like(frame)
                present[view] = 0 if fault.kind == "dropped" else present[view]
            elif fault.kind == "frozen":
                if view not in self._frozen:  # the last frame before the onset
                    self._frozen[view] = self._last.get(view, frame)
                pixels[view] = self._frozen[view].copy()
            elif fault.kind == "slow":
                pixels[view] = self._slow_frame(view, frame)
            else:
                noisy = frame.astype(np.float32) + self._rng.normal(0, NOISE_SIGMA, frame.shape)
                pixels[view] = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        self._last = {v: np.array(obs[ENV_OBS_PIXELS][v]) for v in self.views}
        return {**obs, ENV_OBS_PIXELS: pixels, ENV_OBS_SENSOR_PRESENT: present}

    def _slow_frame(self, view: str, frame: np.ndarray) -> np.ndarray:
        """`frame` when the slow sensor has a new one by this step, else the one it holds."""
        started = self._started.setdefault(view, self._steps)
        index = (self._steps - started) * SLOW_RATE_HZ // FPS  # the sensor's frame number
        if view not in self._held or self._held[view][0] != index:
            self._held[view] = (index, np.array(frame))
        return self._held[view][1].copy()


def _make_faulty(
    make_env: Callable[..., gym.Env], faults: tuple[SensorFault, ...], *args: Any, **kwargs: Any
) -> gym.Env:
    return FaultyEnv(make_env(*args, **kwargs), faults)


def with_faults(
    make_env: Callable[..., gym.Env], faults: tuple[SensorFault, ...]
) -> Callable[..., gym.Env]:
    """`make_env` whose envs inject `faults`; picklable when `make_env` is (vector envs in
    subprocesses need that)."""
    return functools.partial(_make_faulty, make_env, faults)
