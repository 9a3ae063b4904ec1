"""`selvla train --size pi0 --init-from-pi0 FILE --lora --tokenizer DIR` on a tiny random pi0:
the same loop, the routed pi0 with LoRA adapters, an exact resume, an exported policy that
reloads, a closed-loop `selvla eval` and a `selvla serve` of the run, and the refusals before any
work."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from tokenizers import Tokenizer, models, pre_tokenizers

from selvla.cli import main
from selvla.core.constants import (
    ACTION,
    CAMERA_LABELS,
    OBS_STATE,
    ROUTED_VIEWS,
    TASK,
    VIEWS,
    image_key,
)
from selvla.core.errors import CheckpointError, InvalidValueError
from selvla.data import Dataset
from selvla.model.pi0 import PI0_SIZES, Pi0Model, Pi0Policy, save_pi0
from selvla.train import checkpoint
from selvla.train.config import train_config
from selvla.train.trainer import train


@pytest.fixture(scope="module")
def pi0_start(tmp_path_factory):
    """(a tiny random LeRobot-layout pi0 file, a tiny tokenizer folder)."""
    root = tmp_path_factory.mktemp("pi0")
    torch.manual_seed(0)
    # No tensor holds SigLIP's head count: the run loads this 32-wide tower with pi0's 16 heads.
    save_pi0(Pi0Model(PI0_SIZES["tiny"]), root / "model.safetensors")
    words = ["<pad>", "<unk>", "pick", "the", "battery", "wire", "valve", "\n"]
    tokenizer = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tokenizer.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    folder = root / "tokenizer"
    folder.mkdir()
    tokenizer.save(str(folder / "tokenizer.json"))
    settings = {"tokenizer_class": "PreTrainedTokenizerFast", "pad_token": "<pad>"}
    (folder / "tokenizer_config.json").write_text(json.dumps(settings))
    return root / "model.safetensors", folder


def pi0_config(pi0_start, **overrides):
    path, tokenizer = pi0_start
    fields = dict(
        size="pi0", steps=2, batch_size=4, warmup_steps=1, checkpoint_every=1, horizon=4,
        init_from_pi0=str(path), tokenizer=str(tokenizer), lora=True, lora_rank=2,
    )  # fmt: skip
    return train_config("router_wrist_prompt", **{**fields, **overrides})


def test_the_cli_fine_tunes_a_pi0_with_lora(tiny_dataset, pi0_start, tmp_path, capsys):
    path, tokenizer = pi0_start
    out = tmp_path / "run"
    argv = ["train", "--preset", "router_wrist_prompt", "--size", "pi0", "--init-from-pi0",
            str(path), "--lora", "--lora-rank", "2", "--tokenizer", str(tokenizer),
            "--steps", "2", "--batch-size", "4", "--warmup-steps", "0",
            "--data", str(tiny_dataset), "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert "trained 2 steps" in capsys.readouterr().out
    record = json.loads((out / "config.json").read_text())
    assert record["train"]["init_from_pi0"] == str(path) and record["train"]["lora"]
    assert record["policy_config"]["pi0"]["width"] == PI0_SIZES["tiny"].width


def test_two_steps_then_resume_equals_uninterrupted(tiny_dataset, pi0_start, tmp_path):
    config = pi0_config(pi0_start)
    train(config, tiny_dataset, tmp_path / "full", progress=False)
    train(config, tiny_dataset, tmp_path / "cut", stop_after=1, progress=False)
    train(config, tiny_dataset, tmp_path / "cut", resume=True, progress=False)
    full = load_file(str(checkpoint.latest(tmp_path / "full") / "model.safetensors"))
    cut = load_file(str(checkpoint.latest(tmp_path / "cut") / "model.safetensors"))
    assert full.keys() == cut.keys() and any("lora_B" in k for k in full)
    for name in full:
        assert torch.equal(full[name], cut[name]), name
    record = json.loads((tmp_path / "full" / "config.json").read_text())
    assert record["trainable_parameters"] < record["parameters"]
    row = json.loads((tmp_path / "full" / "log.jsonl").read_text().splitlines()[-1])
    assert {"loss", "loss_action", "loss_routing", "router_accuracy"} <= set(row)


def test_the_exported_policy_reloads_and_acts(tiny_dataset, pi0_start, tmp_path):
    config = pi0_config(pi0_start, steps=1)
    train(config, tiny_dataset, tmp_path / "run", progress=False)
    policy = Pi0Policy.from_pretrained(tmp_path / "run" / "policy").eval()
    assert policy.model.lora == {"rank": 2, "alpha": 2}
    dataset = Dataset(tiny_dataset, views=policy.model.routing.views, horizon=4, labels=None)
    sample = dataset[0]
    obs = {k: v for k, v in sample.items() if k not in (ACTION, CAMERA_LABELS)}
    batch = {k: v[None] if isinstance(v, torch.Tensor) else [v] for k, v in obs.items()}
    actions, weights = policy.predict_action_chunk(batch)
    assert actions.shape == (1, 4, 7) and bool(torch.isfinite(actions).all())
    assert weights.shape == (1, 3)


@pytest.fixture(scope="module")
def pi0_run(tiny_dataset, pi0_start, tmp_path_factory):
    """A finished two-step pi0 run, as the resume test trains it."""
    out = tmp_path_factory.mktemp("pi0_run") / "run"
    train(pi0_config(pi0_start), tiny_dataset, out, progress=False)
    return out


def test_selvla_eval_runs_a_pi0_run_closed_loop(pi0_run, tmp_path):
    from selvla.eval.evaluator import evaluate_run

    results = evaluate_run(
        pi0_run, ("battery_sorting",), out_dir=tmp_path, progress=False, trials=1, max_steps=4,
        execute_steps=2, record_trials=0, timeline_trials=1,
    )  # fmt: skip
    task = results["tasks"]["battery_sorting"]
    assert task["episodes"][0]["steps"] == 4 and task["router"]["steps"] == 4
    assert set(task["subtasks"]) == {"normal_battery_on_conveyor", "hot_battery_in_bin"}
    assert results["rollout"]["image_size"] == 32  # the data's side, not SigLIP's 28
    assert results["rollout"]["views"] == list(VIEWS)
    assert results["meta"]["policy_config"]["name"] == "pi0"
    assert {"results.json", "results.md", "timeline_battery_sorting.png"} <= {
        p.name for p in tmp_path.iterdir()
    }


def test_selvla_serve_serves_a_pi0_run_as_local_inference_acts(pi0_run):
    from selvla.eval import protocol
    from selvla.eval.remote import PolicyClient
    from selvla.serve import PolicyServer, ServeSettings
    from selvla.serve.cli import load_run

    settings = ServeSettings(port=0, watchdog=False)
    policy, meta = load_run(pi0_run, settings)
    assert (meta.views, meta.routed_views, meta.preset) == (VIEWS, ROUTED_VIEWS, "pi0")
    assert (meta.image_size, meta.horizon, meta.action_dim, meta.state_dim) == (32, 4, 7, 7)
    assert meta.run == pi0_run.name and meta.max_message_bytes > 4 * 32 * 32 * 3
    assert not meta.privileged and not meta.previous_action
    g = np.random.default_rng(0)
    obs = {image_key(v): g.integers(0, 256, (32, 32, 3), dtype=np.uint8) for v in VIEWS}
    obs[OBS_STATE] = g.normal(size=7).astype(np.float32)
    obs[TASK] = "pick the battery"
    noise = g.normal(size=(4, 7)).astype(np.float32)
    with PolicyServer(policy, settings, meta).running() as url, PolicyClient(url) as client:
        reply = client.infer({**obs, protocol.NOISE: noise})
    batch = {k: torch.from_numpy(v[None]) for k, v in obs.items() if k != TASK}
    local, weights = policy.predict_action_chunk(
        {**batch, TASK: [obs[TASK]]}, noise=torch.from_numpy(noise[None])
    )
    np.testing.assert_array_equal(reply[protocol.ACTIONS], local[0].numpy())
    np.testing.assert_allclose(reply[protocol.ROUTER_WEIGHTS], weights[0].numpy())


def test_selvla_explain_refuses_a_pi0_run_and_says_why(pi0_run):
    from selvla.eval.explain import load_routed_run
    from selvla.eval.rollout import VALIDATION_SEED_START

    with pytest.raises(InvalidValueError, match="explains only SelVLA's own policy"):
        load_routed_run(pi0_run, [VALIDATION_SEED_START])


def test_bad_pi0_runs_are_refused_before_any_work(tiny_dataset, pi0_start, tmp_path):
    with pytest.raises(InvalidValueError, match=r'size="pi0", not \'tiny\''):
        pi0_config(pi0_start, size="tiny")
    with pytest.raises(InvalidValueError, match="tokenizer=FOLDER"):
        pi0_config(pi0_start, tokenizer=None)
    with pytest.raises(InvalidValueError, match='size="pi0" trains a pretrained pi0'):
        pi0_config(pi0_start, init_from_pi0=None, tokenizer=None, lora=False)
    path, tokenizer = pi0_start
    with pytest.raises(InvalidValueError, match="a router preset, not 'rgb_only'"):
        train_config("rgb_only", size="pi0", init_from_pi0=str(path), tokenizer=str(tokenizer))
    missing = pi0_config(pi0_start, init_from_pi0=str(tmp_path / "none.safetensors"))
    with pytest.raises(CheckpointError, match="is not a file"):
        train(missing, tiny_dataset, tmp_path / "run", progress=False)
    bad_tokenizer = pi0_config(pi0_start, tokenizer=str(tmp_path / "none"))
    with pytest.raises(InvalidValueError, match="is not a folder"):
        train(bad_tokenizer, tiny_dataset, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
