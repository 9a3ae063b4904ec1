"""Small synthetic episodes for the data tests: fast, deterministic, with sharp features."""

import numpy as np

from selvla.core.constants import ACTION_DIM, PHASES, ROUTED_VIEWS, STATE_DIM, VIEWS
from selvla.core.episode import Episode


def make_episode(length: int, seed: int, task: str = "battery_sorting", size: int = 16) -> Episode:
    rng = np.random.default_rng(seed)
    # Smooth images (a gradient that moves with time) so lossy video stays close to the source.
    y, x = np.mgrid[0:size, 0:size]
    images = {}
    for v, view in enumerate(VIEWS):
        t = np.arange(length)[:, None, None]
        base = (x[None] * 8 + t * 3 + v * 40) % 256
        frames = np.stack(
            [base, (y[None] * 8 + v * 20 + 0 * t) % 256, np.full_like(base, 60 * v)], -1
        )
        images[view] = frames.astype(np.uint8)
    phase = np.sort(rng.integers(0, len(PHASES), length)).astype(np.int64)
    return Episode(
        task=task,
        prompt=f"do {task}",
        seed=seed,
        images=images,
        state=rng.normal(size=(length, STATE_DIM)).astype(np.float32),
        action=rng.normal(size=(length, ACTION_DIM)).astype(np.float32),
        phase=phase,
        camera_labels={
            "oracle": rng.integers(0, 2, (length, len(ROUTED_VIEWS))).astype(np.float32)
        },
        success={"sub": True},
    )
