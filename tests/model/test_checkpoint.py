import json

import pytest
import torch

from selvla.core.constants import ACTION, CAMERA_LABELS
from selvla.core.errors import CheckpointError
from selvla.model import FORMAT_VERSION, Policy, policy_config
from selvla.model.profiling import synthetic_batch


def obs_and_noise(config, generator):
    batch = synthetic_batch(config, 2, generator=generator)
    obs = {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}
    return obs, torch.randn(2, config.horizon, config.action_dim, generator=generator)


@pytest.mark.parametrize("name", ["static_multimodal", "router_wrist_prompt", "router_wrist_state"])
def test_save_then_load_gives_identical_outputs(name, normalizer, generator, tmp_path):
    extra = {"router_activation": "sigmoid"} if name.startswith("router") else {}
    config = policy_config(name, size="tiny", horizon=5, **extra)
    policy = Policy(config, normalizer).eval()
    with torch.no_grad():  # make the normaliser's values matter: they must travel too
        policy.normalizer.get_buffer("action_loc").add_(0.3)
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = Policy.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.config == config
    obs, noise = obs_and_noise(config, generator)
    a1, w1 = policy.predict_action_chunk(obs, noise=noise)
    a2, w2 = loaded.predict_action_chunk(obs, noise=noise)
    assert torch.equal(a1, a2)
    assert (w1 is None and w2 is None) or torch.equal(w1, w2)
    meta = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert meta["format_version"] == FORMAT_VERSION and meta["policy"]["name"] == name
    assert meta["normalizer"]["modes"]


def test_another_format_version_is_refused(normalizer, tmp_path):
    Policy(policy_config("rgb_only", size="tiny"), normalizer).save_pretrained(tmp_path)
    meta = json.loads((tmp_path / "config.json").read_text())
    meta["format_version"] = FORMAT_VERSION + 1
    (tmp_path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="format_version"):
        Policy.from_pretrained(tmp_path)


def test_a_missing_file_or_mismatched_weights_are_clear_errors(normalizer, tmp_path):
    with pytest.raises(CheckpointError, match="missing"):
        Policy.from_pretrained(tmp_path / "nowhere")
    Policy(policy_config("rgb_only", size="tiny"), normalizer).save_pretrained(tmp_path / "a")
    Policy(policy_config("router_wrist_prompt", size="tiny"), normalizer).save_pretrained(
        tmp_path / "b"
    )
    (tmp_path / "b" / "config.json").replace(tmp_path / "a" / "config.json")
    with pytest.raises(CheckpointError, match="does not match"):
        Policy.from_pretrained(tmp_path / "a")
