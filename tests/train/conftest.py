"""A tiny real dataset (LeRobot layout, 32 px, synthetic frames) shared by the train tests."""

import numpy as np
import pytest
import torch

from selvla.core.constants import ACTION_DIM, ROUTED_VIEWS, STATE_DIM, VIEWS
from selvla.core.episode import Episode

torch.set_num_threads(1)


def synthetic_episode(length: int, seed: int, size: int = 32) -> Episode:
    rng = np.random.default_rng(seed)
    images = {view: rng.integers(0, 255, (length, size, size, 3), dtype=np.uint8) for view in VIEWS}
    return Episode(
        task="battery_sorting",
        prompt="Sort the batteries.",
        seed=seed,
        images=images,
        state=rng.normal(size=(length, STATE_DIM)).astype(np.float32),
        action=rng.normal(size=(length, ACTION_DIM)).astype(np.float32),
        phase=np.zeros(length, dtype=np.int64),
        camera_labels={
            "oracle": rng.integers(0, 2, (length, len(ROUTED_VIEWS))).astype(np.float32)
        },
        success={"sub": True},
    )


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    from selvla.data import DatasetWriter, WriterConfig

    root = tmp_path_factory.mktemp("data") / "tiny"
    with DatasetWriter(root, WriterConfig(image_size=(32, 32))) as writer:
        for seed in range(2):
            writer.add_episode(synthetic_episode(12, seed))
        writer.finalize()
    return root
