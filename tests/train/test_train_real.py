"""The loop on the real tiny policy and a fixture dataset: resume exactness, LoRA, bad input."""

import json

import pytest
import torch
from safetensors.torch import load_file

from selvla.core.errors import DatasetError
from selvla.train import checkpoint
from selvla.train.config import train_config
from selvla.train.trainer import train


def _config(**kw):
    base = dict(size="tiny", steps=2, batch_size=4, warmup_steps=1, checkpoint_every=1, horizon=4)
    return train_config("router_wrist_prompt", **{**base, **kw})


def test_two_steps_then_resume_equals_uninterrupted(tiny_dataset, tmp_path):
    config = _config(ema_decay=0.5)
    train(config, tiny_dataset, tmp_path / "full", progress=False)
    train(config, tiny_dataset, tmp_path / "cut", stop_after=1, progress=False)
    train(config, tiny_dataset, tmp_path / "cut", resume=True, progress=False)
    full = load_file(str(checkpoint.latest(tmp_path / "full") / "model.safetensors"))
    cut = load_file(str(checkpoint.latest(tmp_path / "cut") / "model.safetensors"))
    assert full.keys() == cut.keys()
    changed = 0
    for name in full:
        assert torch.equal(full[name], cut[name]), name
    first = load_file(str(tmp_path / "cut" / "checkpoints" / "step_000001" / "model.safetensors"))
    changed = sum(not torch.equal(first[k], full[k]) for k in full)
    assert changed > 0  # step 2 really trained something
    exported = tmp_path / "cut" / "policy"
    from selvla.model import Policy

    assert Policy.from_pretrained(exported).config.size == "tiny"
    record = json.loads((tmp_path / "cut" / "config.json").read_text())
    assert record["image_size"] == 32 and record["data"]["seeds"] == [0, 1]


def test_metrics_carry_each_loss_term_and_router_accuracy(tiny_dataset, tmp_path):
    train(_config(steps=1, log_every=1), tiny_dataset, tmp_path / "run", progress=False)
    row = json.loads((tmp_path / "run" / "log.jsonl").read_text().splitlines()[-1])
    assert {"loss", "loss_action", "loss_routing", "router_accuracy", "lr"} <= set(row)


def test_lora_fine_tune_from_a_base_run(tiny_dataset, tmp_path):
    base = train_config("channel_concat", size="tiny", steps=1, batch_size=4, horizon=4)
    train(base, tiny_dataset, tmp_path / "base", progress=False)
    fine = _config(steps=1, init_from=str(tmp_path / "base"), lora=True, lora_rank=2)
    train(fine, tiny_dataset, tmp_path / "fine", progress=False)
    record = json.loads((tmp_path / "fine" / "config.json").read_text())
    assert record["init"]["loaded"] > 0 and record["init"]["new"] > 0
    assert record["trainable_parameters"] < record["parameters"]


def test_a_delta_action_policy_trains_with_the_datasets_delta_statistics(tiny_dataset, tmp_path):
    from selvla.core.delta_actions import DELTA_ACTION
    from selvla.data import Dataset
    from selvla.data.normalizer import Normalizer
    from selvla.model import Policy

    config = _config(steps=1, policy_overrides={"delta_actions": True})
    train(config, tiny_dataset, tmp_path / "run", progress=False)
    exported = Policy.from_pretrained(tmp_path / "run" / "policy")
    assert exported.config.delta_actions
    stats = Dataset(tiny_dataset, views=("wrist",), horizon=4, labels=None).stats[DELTA_ACTION]
    expected = Normalizer.from_stats({DELTA_ACTION: stats}, {DELTA_ACTION: "quantile"})
    offsets = torch.randn(3, 4, 7)
    assert torch.allclose(exported.normalizer.normalize(DELTA_ACTION, offsets),
                          expected.normalize(DELTA_ACTION, offsets))  # fmt: skip


def test_missing_dataset_is_a_clear_error(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        train(_config(), tmp_path / "nothing", tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_missing_label_source_is_a_clear_error(tiny_dataset, tmp_path):
    with pytest.raises(DatasetError, match=r"no label source 'vlm'.*it has: oracle"):
        train(_config(labels="vlm_labels"), tiny_dataset, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_image_size_mismatch_is_a_clear_error(tiny_dataset, tmp_path):
    with pytest.raises(DatasetError, match=r"32x32 px.*expects 64x64"):
        train(_config(size="cpu"), tiny_dataset, tmp_path / "run", progress=False)
