import pytest
import torch
from peft.tuners.lora import Linear as LoraLinear

from selvla.core.constants import ACTION, CAMERA_LABELS
from selvla.core.errors import CheckpointError, InvalidValueError
from selvla.model import Policy, apply_lora, count_parameters, load_base_weights, policy_config
from selvla.model.profiling import synthetic_batch


def tiny(name, normalizer, **overrides):
    torch.manual_seed(0)
    return Policy(policy_config(name, size="tiny", **{"horizon": 4, **overrides}), normalizer)


def linear_names(module):
    return {n for n, m in module.named_modules() if isinstance(m, torch.nn.Linear)}


def test_lora_freezes_the_base_and_trains_adapters_router_and_fusion(normalizer, capsys):
    policy = tiny("router_wrist_prompt", normalizer)
    originals = {
        part: linear_names(getattr(policy, part)) for part in ("backbone", "action_expert")
    }
    apply_lora(policy, rank=4)
    printed = capsys.readouterr().out
    trainable = {n for n, p in policy.named_parameters() if p.requires_grad}
    assert f"{count_parameters(policy, trainable_only=True):,} trainable" in printed
    assert trainable, "nothing to train"
    for name in trainable:
        assert "lora_" in name or name.startswith(("router.", "fusion.")), name
    assert any(n.startswith("router.") for n in trainable)
    assert "fusion.gamma" in trainable and "fusion.project.weight" in trainable
    for name, _ in policy.named_parameters():
        if name.startswith(("image_encoder.", "prompt_embedding.", "state_proj.")):
            assert name not in trainable, name
    # every linear layer of backbone and expert now carries a rank-4 adapter
    for part, names in originals.items():
        modules = dict(getattr(policy, part).named_modules())
        assert names
        for name in names:
            assert isinstance(modules[name], LoraLinear), name
            assert modules[name].r["default"] == 4


def test_lora_starts_as_the_identity_and_only_adapters_move(normalizer, generator):
    policy = tiny("router_wrist_prompt", normalizer)
    batch = synthetic_batch(policy.config, 2, generator=generator)
    obs = {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}
    noise = torch.randn(2, 4, 7, generator=generator)
    before, _ = policy.eval().predict_action_chunk(obs, noise=noise)
    apply_lora(policy, rank=4, verbose=False)
    after, _ = policy.predict_action_chunk(obs, noise=noise)
    torch.testing.assert_close(before, after)  # LoRA B starts at zero
    frozen = {n: p.detach().clone() for n, p in policy.named_parameters() if not p.requires_grad}
    optimizer = torch.optim.SGD(policy.trainable_parameters(), lr=0.1)
    loss, _ = policy.train().compute_loss(batch)
    loss.backward()
    optimizer.step()
    for name, param in policy.named_parameters():
        if name in frozen:
            assert torch.equal(param, frozen[name]), name
    lora_b = [p for n, p in policy.named_parameters() if "lora_B" in n]
    assert any(p.abs().sum() > 0 for p in lora_b)


def test_lora_checkpoints_round_trip(normalizer, generator, tmp_path):
    policy = apply_lora(tiny("router_wrist_prompt", normalizer), rank=2, verbose=False)
    with torch.no_grad():
        for name, param in policy.named_parameters():
            if "lora_B" in name:
                param.normal_(generator=generator)
    policy.save_pretrained(tmp_path)
    loaded = Policy.from_pretrained(tmp_path)
    assert loaded.lora == {"rank": 2, "alpha": 2}
    batch = synthetic_batch(policy.config, 1, generator=generator)
    obs = {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}
    noise = torch.randn(1, 4, 7, generator=generator)
    assert torch.equal(
        policy.eval().predict_action_chunk(obs, noise=noise)[0],
        loaded.eval().predict_action_chunk(obs, noise=noise)[0],
    )


def test_lora_twice_or_rank_zero_is_refused(normalizer):
    policy = apply_lora(tiny("router_wrist_prompt", normalizer), rank=2, verbose=False)
    with pytest.raises(InvalidValueError, match="already"):
        apply_lora(policy)
    with pytest.raises(InvalidValueError, match="rank"):
        apply_lora(tiny("rgb_only", normalizer), rank=0)


@pytest.mark.parametrize("base_name", ["rgb_only", "static_multimodal", "channel_concat"])
def test_base_weights_load_into_a_routed_policy(base_name, normalizer):
    base = tiny(base_name, normalizer)
    torch.manual_seed(1)
    routed = Policy(policy_config("router_wrist_prompt", size="tiny", horizon=4), normalizer)
    report = load_base_weights(routed, base)
    ours, theirs = routed.state_dict(), base.state_dict()
    for key in report["loaded"]:
        assert torch.equal(ours[key], theirs[key]), key
    assert any(k.startswith("backbone.") for k in report["loaded"])
    assert any(k.startswith("action_expert.") for k in report["loaded"])
    assert all(
        k.startswith(("router.", "fusion.", "image_encoder.view_embedding.")) for k in report["new"]
    )
    assert any(k.startswith("router.") for k in report["new"])
    assert ("fusion.project.weight" in report["loaded"]) == (base_name == "channel_concat")


def test_base_weights_of_another_size_or_horizon_are_refused(normalizer):
    routed = tiny("router_wrist_prompt", normalizer)
    with pytest.raises(CheckpointError, match=r"action_expert\.position"):
        load_base_weights(routed, tiny("channel_concat", normalizer, horizon=8))
    with pytest.raises(CheckpointError, match="LoRA"):
        load_base_weights(routed, apply_lora(tiny("channel_concat", normalizer), verbose=False))
