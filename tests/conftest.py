"""What every test shares: one thread, headless MuJoCo, and the folder of `synthetic`.

pytest imports this file before any test module and before the per-directory conftests, so these
settings hold wherever a run starts. One thread, because the machines that run the suite share
two cores between several runs. The environment is set before this file imports torch, and the
subprocesses that tests start inherit it. This folder has no `__init__.py`, so pytest puts it on
`sys.path`: tests import the shared factory as `from synthetic import make_episode`. Tests that
need a trained routed policy share `tiny_routed_run`: a real tiny policy, one training step on a
32 px fixture dataset.
"""

import os

import numpy as np
import pytest

os.environ["OMP_NUM_THREADS"] = "1"
os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the caller chose another

import torch  # after OMP_NUM_THREADS is set

torch.set_num_threads(1)

from selvla.core.constants import ROUTED_VIEWS  # noqa: E402
from synthetic import make_episode  # noqa: E402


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
