"""A tiny trained routed run (real tiny policy, one training step on a 32 px fixture dataset)."""

import numpy as np
import pytest

from selvla.core.constants import ROUTED_VIEWS
from synthetic import make_episode


@pytest.fixture(scope="session")
def tiny_routed_run(tmp_path_factory):
    from selvla.data import DatasetWriter, WriterConfig
    from selvla.train.config import train_config
    from selvla.train.trainer import train

    root = tmp_path_factory.mktemp("explain_run")
    with DatasetWriter(root / "data", WriterConfig(image_size=(32, 32))) as writer:
        for seed in range(2):
            writer.add_episode(
                make_episode(
                    10, seed, "valve_operation", size=32, pixels="noise", scale=0.1,
                    phase=np.zeros(10, dtype=np.int64),
                    camera_labels=np.ones((10, len(ROUTED_VIEWS)), np.float32),
                )
            )  # fmt: skip
        writer.finalize()
    config = train_config(
        "router_wrist_prompt",
        size="tiny",
        steps=2,
        batch_size=4,
        warmup_steps=0,
        horizon=4,
        export_every=1,
    )
    train(config, root / "data", root / "run", progress=False)
    return root / "run"
