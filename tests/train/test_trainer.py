import json
import shutil

import pytest
import torch
from safetensors.torch import load_file
from train_fakes import fake_builders

from selvla.core.errors import CheckpointError, InvalidValueError
from selvla.train import checkpoint
from selvla.train.config import train_config
from selvla.train.run_folder import POLICY_STEPS_DIR, exported_at, policy_dir, read_run
from selvla.train.trainer import train

torch.set_num_threads(1)


def _config(**kw):
    base = dict(
        size="tiny",
        steps=6,
        batch_size=5,
        warmup_steps=2,
        checkpoint_every=2,
        log_every=1,
        ema_decay=0.9,
        horizon=4,
    )
    return train_config("router_wrist_prompt", **{**base, **kw})


def _state(run):
    ckpt = checkpoint.latest(run)
    weights = load_file(str(ckpt / "model.safetensors"))
    state = torch.load(ckpt / "training_state.pt", weights_only=False)
    return weights, state


def test_resume_reproduces_an_uninterrupted_run(tmp_path):
    # 24 samples / batch 5 = 4 batches per epoch: step 6 crosses an epoch boundary and the
    # interruption at step 3 lands mid-epoch, off a checkpoint boundary of the full run.
    config = _config(checkpoint_every=3)
    full = train(config, tmp_path / "d", tmp_path / "full", progress=False, **fake_builders())
    train(config, tmp_path / "d", tmp_path / "cut", stop_after=3, progress=False, **fake_builders())
    assert not (tmp_path / "cut" / "policy").exists()  # an interrupted run exports nothing
    resumed = train(
        config, tmp_path / "d", tmp_path / "cut", resume=True, progress=False, **fake_builders()
    )
    assert full.steps == resumed.steps == 6
    (w_full, s_full), (w_cut, s_cut) = _state(tmp_path / "full"), _state(tmp_path / "cut")
    for name in w_full:
        assert torch.equal(w_full[name], w_cut[name]), name
    for name, value in s_full["ema"]["shadow"].items():
        assert torch.equal(value, s_cut["ema"]["shadow"][name]), name
    assert torch.equal(s_full["rng"]["torch"], s_cut["rng"]["torch"])
    assert (s_full["epoch"], s_full["batch_in_epoch"]) == (s_cut["epoch"], s_cut["batch_in_epoch"])
    assert s_full["scheduler"] == s_cut["scheduler"]
    exported_full = load_file(str(tmp_path / "full" / "policy" / "m.st"))
    exported_cut = load_file(str(tmp_path / "cut" / "policy" / "m.st"))
    for name in exported_full:
        assert torch.equal(exported_full[name], exported_cut[name])
    log = [json.loads(x) for x in (tmp_path / "cut" / "log.jsonl").read_text().splitlines()]
    assert [row["step"] for row in log] == [1, 2, 3, 4, 5, 6]
    assert {"loss", "loss_action", "router_accuracy", "lr", "grad_norm"} <= set(log[-1])


def test_run_folder_records_the_resolved_config(tmp_path):
    train(_config(steps=2), tmp_path / "d", tmp_path / "run", progress=False, **fake_builders())
    record = json.loads((tmp_path / "run" / "config.json").read_text())
    assert record["train"]["policy"] == "router_wrist_prompt"
    assert record["label_source"] == "oracle"
    assert record["routing_loss_weight"] == 0.1
    assert record["trainable_parameters"] == 7 * 28 + 28


def test_existing_run_needs_resume(tmp_path):
    train(_config(steps=2), tmp_path / "d", tmp_path / "run", progress=False, **fake_builders())
    with pytest.raises(InvalidValueError, match="--resume"):
        train(_config(steps=2), tmp_path / "d", tmp_path / "run", progress=False, **fake_builders())


def test_resume_with_another_config_is_refused(tmp_path):
    train(_config(steps=2), tmp_path / "d", tmp_path / "run", progress=False, **fake_builders())
    with pytest.raises(InvalidValueError, match="lr"):
        train(
            _config(steps=4, lr=1e-2),
            tmp_path / "d",
            tmp_path / "run",
            resume=True,
            progress=False,
            **fake_builders(),
        )


def test_checkpoint_of_another_format_version_is_refused_before_work(tmp_path):
    train(_config(steps=2), tmp_path / "d", tmp_path / "run", progress=False, **fake_builders())
    meta = tmp_path / "run" / "checkpoints" / "step_000002" / "checkpoint.json"
    meta.write_text(json.dumps({"format_version": 99, "step": 2}))
    touched = []
    builders = fake_builders() | {"check_data": lambda c, p: touched.append(p) or {}}
    with pytest.raises(CheckpointError, match="format version 99"):
        train(_config(steps=4), tmp_path / "d", tmp_path / "run", resume=True, **builders)
    assert not touched


def test_lora_without_a_base_run_is_refused():
    with pytest.raises(InvalidValueError, match="init_from"):
        _config(lora=True)


def test_init_from_a_missing_run_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match="no exported policy"):
        train(
            _config(init_from=str(tmp_path / "nope")),
            tmp_path / "d",
            tmp_path / "run",
            **fake_builders(),
        )


def test_export_every_keeps_intermediate_policies(tmp_path):
    config = _config(export_every=2)
    train(config, tmp_path / "d", tmp_path / "run", progress=False, **fake_builders())
    exported = sorted(p.name for p in (tmp_path / "run" / POLICY_STEPS_DIR).iterdir())
    assert exported == ["step_000002", "step_000004"]  # the final step is `policy/`
    assert policy_dir(tmp_path / "run", 4) == tmp_path / "run" / POLICY_STEPS_DIR / "step_000004"
    assert policy_dir(tmp_path / "run") == tmp_path / "run" / "policy"
    first = load_file(str(policy_dir(tmp_path / "run", 2) / "m.st"))
    final = load_file(str(policy_dir(tmp_path / "run") / "m.st"))
    assert any(not torch.equal(first[name], final[name]) for name in final)
    with pytest.raises(InvalidValueError, match="step_000002"):
        policy_dir(tmp_path / "run", 3)
    # While a run still trains (no final policy yet), its exports can already be read.
    shutil.rmtree(tmp_path / "run" / "policy")
    assert read_run(tmp_path / "run", 2)["train"]["export_every"] == 2
    with pytest.raises(CheckpointError, match="no exported policy yet"):
        read_run(tmp_path / "run")
    with pytest.raises(InvalidValueError, match="step_000004"):
        read_run(tmp_path / "run", 3)


def test_a_negative_export_interval_is_refused():
    with pytest.raises(InvalidValueError, match="export_every"):
        _config(export_every=-1)


def test_a_resumed_run_exports_the_policy_of_the_step_it_stopped_at(tmp_path):
    # Stopped at an export step after its checkpoint but before the export (a crash there).
    config = _config(export_every=2)
    train(config, tmp_path / "d", tmp_path / "run", stop_after=4, progress=False, **fake_builders())
    shutil.rmtree(exported_at(tmp_path / "run", 4))
    train(config, tmp_path / "d", tmp_path / "run", resume=True, progress=False, **fake_builders())
    assert exported_at(tmp_path / "run", 4).is_dir()


def test_a_resumed_run_counts_the_seconds_of_every_call(tmp_path):
    config = _config(checkpoint_every=3)
    cut = train(
        config, tmp_path / "d", tmp_path / "cut", stop_after=3, progress=False, **fake_builders()
    )
    counted = _state(tmp_path / "cut")[1]["seconds"]
    assert 0 < counted <= cut.total_seconds <= cut.seconds  # the checkpoint, before the return
    resumed = train(
        config, tmp_path / "d", tmp_path / "cut", resume=True, progress=False, **fake_builders()
    )
    assert resumed.total_seconds == pytest.approx(counted + resumed.seconds, abs=0.5)
    assert resumed.total_seconds > resumed.seconds
    assert _state(tmp_path / "cut")[1]["seconds"] > counted


def test_a_checkpoint_from_before_seconds_were_counted_leaves_the_total_unknown(tmp_path):
    config = _config(checkpoint_every=3)
    train(config, tmp_path / "d", tmp_path / "cut", stop_after=3, progress=False, **fake_builders())
    path = checkpoint.latest(tmp_path / "cut") / "training_state.pt"
    state = torch.load(path, weights_only=False)
    del state["seconds"]
    torch.save(state, path)
    resumed = train(
        config, tmp_path / "d", tmp_path / "cut", resume=True, progress=False, **fake_builders()
    )
    assert resumed.steps == 6 and resumed.total_seconds is None
    assert _state(tmp_path / "cut")[1]["seconds"] is None
