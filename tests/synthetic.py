"""Synthetic episodes and datasets, the one factory every test directory builds them with.

Fast and deterministic: everything random comes from `np.random.default_rng(seed)`, drawn in the
order images, state, action, phase, camera labels, and only for what the caller does not give.
It knows `selvla.core` and the data writer, no model and no simulator. The root conftest puts
this folder on `sys.path`, so tests import it as `synthetic`.
"""

from pathlib import Path
from typing import Literal

import numpy as np

from selvla.core.constants import ACTION_DIM, PHASES, ROUTED_VIEWS, STATE_DIM, VIEWS
from selvla.core.episode import Episode
from selvla.data.writer import DatasetWriter, WriterConfig

SIZE = 16


def make_episode(
    length: int,
    seed: int,
    task: str = "battery_sorting",
    *,
    size: int = SIZE,
    pixels: Literal["gradient", "noise"] = "gradient",
    scale: float = 1.0,
    phase: np.ndarray | None = None,
    camera_labels: np.ndarray | None = None,
    prompt: str | None = None,
) -> Episode:
    """An episode of `length` frames of every view in `VIEWS`.

    Args:
        length: T, frames.
        seed: seeds the random arrays and is recorded as the episode's seed.
        task: the task name; the default prompt is made from it.
        size: frames are size × size.
        pixels: "gradient", smooth gradients moving over time (a lossy codec stays close to
            them, so decoded frames can be compared within a tolerance); or "noise", uniform
            random pixels (incompressible, nothing to compare but shapes).
        scale: the standard deviation of the random state and action.
        phase: int64[T] indices into `PHASES`; default random, sorted (phases advance).
        camera_labels: float32[T, len(ROUTED_VIEWS)] oracle labels; default random 0/1.
        prompt: the instruction; default "please do <task in words>".
    """
    rng = np.random.default_rng(seed)
    if pixels == "gradient":
        images = _gradients(length, size, seed)
    else:
        shape = (length, size, size, 3)
        images = {view: rng.integers(0, 255, shape, dtype=np.uint8) for view in VIEWS}
    state = rng.normal(size=(length, STATE_DIM)).astype(np.float32) * scale
    action = rng.normal(size=(length, ACTION_DIM)).astype(np.float32) * scale
    if phase is None:
        phase = np.sort(rng.integers(0, len(PHASES), length)).astype(np.int64)
    if camera_labels is None:
        camera_labels = rng.integers(0, 2, (length, len(ROUTED_VIEWS))).astype(np.float32)
    return Episode(
        task=task,
        prompt=prompt or f"please do {task.replace('_', ' ')}",
        seed=seed,
        images=images,
        state=state,
        action=action,
        phase=phase,
        camera_labels={"oracle": camera_labels},
        success={"first": True, "second": True},
    )


def _gradients(length: int, size: int, seed: int) -> dict[str, np.ndarray]:
    """Per view: red ramps along x and brightens over time, green ramps along y, blue is flat."""
    y, x = np.mgrid[0:size, 0:size]
    t = np.arange(length)[:, None, None]
    images = {}
    for v, view in enumerate(VIEWS):
        red = 30 + 6 * x[None] + t + 10 * v
        green = 40 + 5 * y[None] + 0 * t + 20 * v
        blue = np.full_like(red, 50 + 30 * v + seed % 7)
        images[view] = np.clip(np.stack([red, green, blue], -1), 0, 255).astype(np.uint8)
    return images


def make_episodes(lengths: list[int], tasks: list[str] | None = None, **kwargs) -> list[Episode]:
    """Episode i has `lengths[i]` frames and seed i; `kwargs` go to every `make_episode`."""
    tasks = tasks or ["battery_sorting"] * len(lengths)
    return [
        make_episode(n, i, task, **kwargs)
        for i, (n, task) in enumerate(zip(lengths, tasks, strict=True))
    ]


def write_dataset(
    root: Path, episodes: list[Episode], codec: str = "h264", config: WriterConfig | None = None
) -> Path:
    """A finished dataset of `episodes`; `config` defaults to their frame size and `codec`."""
    if config is None:
        size = episodes[0].images[VIEWS[0]].shape[1:3]
        config = WriterConfig(image_size=size, codec=codec)
    with DatasetWriter(root, config) as writer:
        for episode in episodes:
            writer.add_episode(episode)
        return writer.finalize()
