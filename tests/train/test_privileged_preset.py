"""The `privileged` training preset (the skill ceiling): rgb_only's recipe plus the hidden
variable; a dataset that lacks it is refused before any work, one that has it trains."""

import dataclasses

import numpy as np
import pytest

from selvla.core.errors import DatasetError
from selvla.model import Policy
from selvla.train import checkpoint
from selvla.train.config import TRAIN_PRESETS, train_config
from selvla.train.trainer import train
from synthetic import make_episode

TINY = dict(size="tiny", steps=1, batch_size=4, warmup_steps=0, horizon=4)


def test_the_preset_is_rgb_only_with_the_hidden_variable_and_no_labels():
    config = train_config("privileged")
    assert config.label_source is None and config.routing_loss_weight == 0.0
    policy, rgb = config.policy_config(), TRAIN_PRESETS["rgb_only"].policy_config()
    assert policy.privileged and policy.views == ("wrist", "external")
    assert dataclasses.replace(policy, name="rgb_only", privileged=False) == rgb


def test_a_dataset_without_the_hidden_variable_is_refused(tiny_dataset, tmp_path):
    with pytest.raises(
        DatasetError,
        match=r"no 'observation.privileged' feature .* policy 'privileged' reads .*re-collect",
    ):
        train(train_config("privileged", **TINY), tiny_dataset, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_it_trains_on_a_dataset_with_the_hidden_variable(tmp_path):
    from selvla.data import DatasetWriter, WriterConfig

    with DatasetWriter(tmp_path / "data", WriterConfig(image_size=(32, 32))) as writer:
        for seed in range(2):
            episode = make_episode(8, seed, size=32, pixels="noise")
            episode.privileged = np.full((8, 1), float(seed), np.float32)
            writer.add_episode(episode)
        writer.finalize()
    train(train_config("privileged", **TINY), tmp_path / "data", tmp_path / "run", progress=False)
    exported = Policy.from_pretrained(tmp_path / "run" / "policy")
    assert exported.config.privileged and exported.privileged_proj is not None
    assert checkpoint.latest(tmp_path / "run") is not None
