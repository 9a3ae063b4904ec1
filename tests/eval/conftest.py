"""A tiny trained run (real tiny policy, fixture dataset at 32 px) for the eval tests."""

import numpy as np
import pytest

from selvla.core.constants import ROUTED_VIEWS
from selvla.core.episode import Episode
from synthetic import make_episode


def _episode(length: int, seed: int, size: int = 32) -> Episode:
    return make_episode(
        length,
        seed,
        size=size,
        pixels="noise",
        scale=0.1,
        phase=np.zeros(length, dtype=np.int64),
        camera_labels=np.ones((length, len(ROUTED_VIEWS)), np.float32),
    )


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    from selvla.data import DatasetWriter, WriterConfig
    from selvla.train.config import train_config
    from selvla.train.trainer import train

    root = tmp_path_factory.mktemp("eval_data")
    with DatasetWriter(root / "data", WriterConfig(image_size=(32, 32))) as writer:
        for seed in range(2):
            writer.add_episode(_episode(10, seed))
        writer.finalize()
    config = train_config(
        "router_wrist_prompt", size="tiny", steps=1, batch_size=4, warmup_steps=0, horizon=4
    )
    train(config, root / "data", root / "run", progress=False)
    return root / "run"
