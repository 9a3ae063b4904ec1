"""A tiny trained run (real tiny policy, fixture dataset at 32 px) for the eval tests."""

import numpy as np
import pytest
import torch

from selvla.core.constants import ACTION_DIM, ROUTED_VIEWS, STATE_DIM, VIEWS
from selvla.core.episode import Episode

torch.set_num_threads(1)


def _episode(length: int, seed: int, size: int = 32) -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(
        task="battery_sorting",
        prompt="Sort the batteries.",
        seed=seed,
        images={v: rng.integers(0, 255, (length, size, size, 3), np.uint8) for v in VIEWS},
        state=rng.normal(size=(length, STATE_DIM)).astype(np.float32) * 0.1,
        action=rng.normal(size=(length, ACTION_DIM)).astype(np.float32) * 0.1,
        phase=np.zeros(length, dtype=np.int64),
        camera_labels={"oracle": np.ones((length, len(ROUTED_VIEWS)), np.float32)},
        success={"sub": True},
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
