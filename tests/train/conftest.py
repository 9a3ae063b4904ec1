"""A tiny real dataset (LeRobot layout, 32 px, synthetic frames) shared by the train tests."""

import numpy as np
import pytest

from selvla.core.episode import Episode
from synthetic import make_episode


def synthetic_episode(length: int, seed: int, size: int = 32) -> Episode:
    return make_episode(
        length, seed, size=size, pixels="noise", phase=np.zeros(length, dtype=np.int64)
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
