"""The skill ceilings' training presets: `privileged` (rgb_only's recipe plus the hidden
variable) and `privileged_router` (the paper's router's, with its labels, plus it). A dataset
that lacks it (or holds the episode's bit of older collections) is refused before any work,
one that has it trains, and a run trained on the episode's bit is not evaluated."""

import dataclasses
import json

import numpy as np
import pytest

from selvla.core.errors import CheckpointError, DatasetError
from selvla.data import layout
from selvla.eval.evaluator import check_privileged_signal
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


def test_the_router_ceiling_is_the_routers_recipe_with_the_hidden_variable():
    config, router = train_config("privileged_router"), train_config("router_wrist_prompt")
    assert config.policy_config().privileged
    assert dataclasses.replace(config, policy="router_wrist_prompt") == router  # labels too


def test_a_dataset_without_the_hidden_variable_is_refused(tiny_dataset, tmp_path):
    with pytest.raises(
        DatasetError,
        match=r"no 'observation.privileged' feature .* policy 'privileged' reads .*re-collect",
    ):
        train(train_config("privileged", **TINY), tiny_dataset, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def _privileged_dataset(root):
    from selvla.data import DatasetWriter, WriterConfig

    with DatasetWriter(root, WriterConfig(image_size=(32, 32))) as writer:
        for seed in range(2):
            episode = make_episode(8, seed, size=32, pixels="noise")
            episode.privileged = np.full((8, 1), float(seed), np.float32)
            writer.add_episode(episode)
        writer.finalize()
    return root


@pytest.mark.parametrize("ceiling", ["privileged", "privileged_router"])
def test_it_trains_on_a_dataset_with_the_hidden_variable(ceiling, tmp_path):
    data = _privileged_dataset(tmp_path / "data")
    train(train_config(ceiling, **TINY), data, tmp_path / "run", progress=False)
    exported = Policy.from_pretrained(tmp_path / "run" / "policy")
    assert exported.config.privileged and exported.privileged_proj is not None
    assert checkpoint.latest(tmp_path / "run") is not None
    record = json.loads((tmp_path / "run" / "config.json").read_text())
    assert record["data"]["privileged"] == layout.PRIVILEGED_NAME
    check_privileged_signal(tmp_path / "run", record, True)  # evaluated as it trained
    record["data"]["privileged"] = None  # a run from before the per-step signal
    with pytest.raises(CheckpointError, match=r"episode's hidden bit.*Retrain"):
        check_privileged_signal(tmp_path / "run", record, True)
    check_privileged_signal(tmp_path / "run", record, False)  # another preset reads no signal


def test_a_dataset_of_the_episodes_bit_is_refused(tmp_path):
    data = _privileged_dataset(tmp_path / "data")
    info = json.loads((data / layout.INFO_PATH).read_text())
    info["features"]["observation.privileged"]["names"] = ["hidden_value"]
    (data / layout.INFO_PATH).write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"holds the episode's hidden bit.*re-collect"):
        train(train_config("privileged", **TINY), data, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
