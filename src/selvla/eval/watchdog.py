"""The sensor watchdog: a failed camera stream becomes a missing sensor before the policy sees it.

A real sensor fails in ways that still deliver frames: a thermal camera that drops out sends
black frames, a tactile gel's driver repeats its last frame, an overexposed camera saturates.
The policy was trained to ignore a view whose mask is False (its features are zeroed and its
router weight forced to 0), not to read garbage as if it were valid; the watchdog turns each of
these failures into that mask. It sits in the one input path that local evaluation
(`selvla.eval.rollout`) and the policy server (`selvla.serve`) share: a batch of the data
contract, just before `predict_action_chunk`.

Per frame [S, S, 3] uint8 of a watched view:

- black: at least `fraction` of the pixels have every channel ≤ `dark_level`;
- saturated: at least `fraction` of the pixels have every channel ≥ `bright_level`;
- frozen: the frame is bit-identical to the previous frame of the same stream, `frozen_after`
  times in a row. Every sensor has per-pixel noise, so a healthy stream never repeats a whole
  frame exactly; a stream queried faster than its sensor's frame rate repeats frames while
  healthy and needs a larger count of its own (`view_frozen_after`; the CLIs' `--frozen-after
  VIEW=N`): a 9 Hz thermal camera read by a 15 Hz control loop repeats 6 frames in 15, never
  twice in a row, so a count of 2 keeps it.

Healthy frames of the simulated work cell (64 px, 3 tasks, 200 expert steps) have at most 6.4 %
dark and 2 % saturated pixels, far from the default 95 %. Heavy pixel noise is not detected: a
noisy frame is neither dark, bright nor repeated (measured in `selvla bench faults`).

State is kept per stream (an env's trial, a server connection) and per view; `forget` drops a
stream when its episode or connection ends. Knows nothing of models, envs or sockets.
"""

from collections.abc import Hashable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from selvla.core.constants import image_key, image_mask_key
from selvla.core.errors import InvalidValueError

BLACK, SATURATED, FROZEN = "black", "saturated", "frozen"
REASONS = (BLACK, SATURATED, FROZEN)


@dataclass(frozen=True)
class WatchdogConfig:
    """Thresholds of the watchdog.

    Attributes:
        dark_level: a channel value at or below it is dark (8-bit).
        bright_level: a channel value at or above it is saturated (8-bit).
        fraction: share of dark (or saturated) pixels that makes the frame black (saturated).
        frozen_after: consecutive exact repeats of the previous frame that make it frozen.
        view_frozen_after: {view: count} replacing `frozen_after` for those views (a sensor
            slower than the rate it is read at).
    """

    dark_level: int = 8
    bright_level: int = 247
    fraction: float = 0.95
    frozen_after: int = 1
    view_frozen_after: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 0 <= self.dark_level < self.bright_level <= 255:
            raise InvalidValueError("watchdog levels: expected 0 <= dark < bright <= 255")
        if not 0 < self.fraction <= 1:
            raise InvalidValueError(f"watchdog fraction={self.fraction}: expected (0, 1]")
        for view, count in {"": self.frozen_after, **self.view_frozen_after}.items():
            if isinstance(count, bool) or not isinstance(count, int) or count < 1:
                name = f"{view} " if view else ""
                raise InvalidValueError(
                    f"watchdog {name}frozen_after={count!r}: expected a whole number of "
                    "repeated frames >= 1"
                )

    def frozen_after_for(self, view: str) -> int:
        """The count of exact repeats that makes a frame of `view` frozen."""
        return self.view_frozen_after.get(view, self.frozen_after)


def parse_frozen_after(items: Sequence[str], views: Sequence[str]) -> dict[str, int]:
    """`VIEW=N` strings (the CLIs' `--frozen-after`) → {view: N}: each view one of `views`
    and named once, N a whole number of repeated frames >= 1."""
    counts: dict[str, int] = {}
    for item in items:
        view, sep, count = item.partition("=")
        if not sep or not count.strip().isdigit():
            raise InvalidValueError(
                f"frozen_after {item!r}: expected VIEW=N, N a whole number of repeated frames"
            )
        if view not in views:
            raise InvalidValueError(f"frozen_after {item!r}: the policy reads only {tuple(views)}")
        if view in counts:
            raise InvalidValueError(f"frozen_after {item!r}: {view} is named twice")
        counts[view] = int(count)
    WatchdogConfig(view_frozen_after=counts)  # refuses a count of 0
    return counts


def check_watchdog_on(frozen_after: Sequence[str], watchdog: bool) -> None:
    """Refuse per-view counts (`frozen_after`) given to a watchdog that is off."""
    if frozen_after and not watchdog:
        raise InvalidValueError("frozen_after sets the watchdog's counts: turn on watchdog")


def frame_fault(frame: np.ndarray, config: WatchdogConfig) -> str | None:
    """BLACK or SATURATED for a frame uint8 [S, S, 3] that is one, else None (frozen needs the
    stream's history: see `SensorWatchdog`)."""
    pixels = frame.reshape(-1, frame.shape[-1])
    needed = config.fraction * frame.size
    # A frame has that many dark pixels only if it has at least as many dark values: counting
    # values first skips the per-pixel test on almost every healthy frame (it is ~20× cheaper).
    if np.count_nonzero(frame <= config.dark_level) >= needed and (
        float((pixels <= config.dark_level).all(axis=1).mean()) >= config.fraction
    ):
        return BLACK
    if np.count_nonzero(frame >= config.bright_level) >= needed and (
        float((pixels >= config.bright_level).all(axis=1).mean()) >= config.fraction
    ):
        return SATURATED
    return None


@dataclass
class _Stream:
    """What the watchdog remembers of one view of one stream."""

    previous: np.ndarray | None = None
    repeats: int = 0


@dataclass
class SensorWatchdog:
    """Masks the watched views of a batch whose frames are black, saturated or frozen.

    `views`: the views to watch (the anchor may be among them: a masked anchor reaches the policy
    as a missing wrist camera, which it reads as zeros).
    """

    views: tuple[str, ...]
    config: WatchdogConfig = field(default_factory=WatchdogConfig)
    _streams: dict[tuple[Hashable, str], _Stream] = field(default_factory=dict, repr=False)

    def check(self, stream: Hashable, view: str, frame: np.ndarray) -> str | None:
        """The fault of `frame` [S, S, 3] uint8, the newest of `view` in `stream`, or None.

        Every frame passed updates the stream's history, so call it once per frame received.
        """
        state = self._streams.setdefault((stream, view), _Stream())
        repeated = state.previous is not None and np.array_equal(frame, state.previous)
        state.repeats = state.repeats + 1 if repeated else 0
        state.previous = np.array(frame, copy=True)
        # A black or saturated frame repeats too; name what it shows, not that it repeats.
        fault = frame_fault(frame, self.config)
        if fault is None and state.repeats >= self.config.frozen_after_for(view):
            return FROZEN
        return fault

    def apply(
        self, batch: MutableMapping[str, Any], streams: Sequence[Hashable]
    ) -> list[dict[str, str]]:
        """Check every watched view of every row and set the masks of faulty ones to False.

        batch: the data contract, `image_key(v)` uint8 [B, S, S, 3] (tensor or array) and
        optionally `image_mask_key(v)` bool [B]; streams: B stream ids, row by row. Rows whose
        mask is already False (a missing sensor) are skipped and leave no history. Returns,
        per row, {view: reason} of the views it masked. The batch is changed in place.
        """
        flags: list[dict[str, str]] = [{} for _ in streams]
        for view in self.views:
            key, mask_key = image_key(view), image_mask_key(view)
            if key not in batch:
                continue
            images = batch[key]
            mask = batch.get(mask_key)
            keep = (torch.ones(len(streams), dtype=torch.bool) if mask is None
                    else torch.as_tensor(mask, dtype=torch.bool).clone())  # fmt: skip
            for row, stream in enumerate(streams):
                if not bool(keep[row]):
                    continue
                frame = images[row]
                frame = frame.numpy() if isinstance(frame, torch.Tensor) else np.asarray(frame)
                reason = self.check(stream, view, frame)
                if reason is not None:
                    flags[row][view] = reason
                    keep[row] = False
            batch[mask_key] = keep
        return flags

    def forget(self, stream: Hashable) -> None:
        """Drop what is remembered of `stream` (its episode or connection has ended)."""
        for key in [k for k in self._streams if k[0] == stream]:
            del self._streams[key]
