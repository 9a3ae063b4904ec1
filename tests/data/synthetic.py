"""Small synthetic episodes and datasets for the data tests: fast, deterministic."""

from pathlib import Path

import numpy as np

from selvla.core.constants import ACTION_DIM, PHASES, ROUTED_VIEWS, STATE_DIM, VIEWS
from selvla.core.episode import Episode
from selvla.data.writer import DatasetWriter, WriterConfig

SIZE = 16


def make_episode(
    length: int, seed: int, task: str = "battery_sorting", size: int = SIZE
) -> Episode:
    """Smooth moving gradients (lossy video stays close to them) and random robot arrays."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size]
    t = np.arange(length)[:, None, None]
    images = {}
    for v, view in enumerate(VIEWS):
        red = 30 + 6 * x[None] + t + 10 * v
        green = 40 + 5 * y[None] + 0 * t + 20 * v
        blue = np.full_like(red, 50 + 30 * v + seed % 7)
        images[view] = np.clip(np.stack([red, green, blue], -1), 0, 255).astype(np.uint8)
    return Episode(
        task=task,
        prompt=f"please do {task.replace('_', ' ')}",
        seed=seed,
        images=images,
        state=rng.normal(size=(length, STATE_DIM)).astype(np.float32),
        action=rng.normal(size=(length, ACTION_DIM)).astype(np.float32),
        phase=np.sort(rng.integers(0, len(PHASES), length)).astype(np.int64),
        camera_labels={
            "oracle": rng.integers(0, 2, (length, len(ROUTED_VIEWS))).astype(np.float32)
        },
        success={"first": True, "second": True},
    )


def make_episodes(lengths: list[int], tasks: list[str] | None = None) -> list[Episode]:
    tasks = tasks or ["battery_sorting"] * len(lengths)
    return [
        make_episode(n, i, task) for i, (n, task) in enumerate(zip(lengths, tasks, strict=True))
    ]


def write_dataset(root: Path, episodes: list[Episode], codec: str = "h264") -> Path:
    config = WriterConfig(image_size=(SIZE, SIZE), codec=codec)
    with DatasetWriter(root, config) as writer:
        for episode in episodes:
            writer.add_episode(episode)
        return writer.finalize()
