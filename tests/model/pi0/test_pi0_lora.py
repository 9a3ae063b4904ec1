"""LoRA on a routed pi0: adapters on both Gemmas and the action heads, router and fusion in
full, everything else frozen; the adapted model starts as the base and merges back into it."""

import pytest
import torch
from peft.tuners.lora import Linear as LoraLinear
from torch import nn

from selvla.core.errors import InvalidValueError
from selvla.model.pi0 import (
    Pi0TrainingBatch,
    RoutedPi0Model,
    apply_pi0_lora,
    load_pi0,
    lora_targets,
    merge_pi0_lora,
    routed_pi0_loss,
    save_pi0,
)

VIEWS = 4
ACTION_HEADS = {
    "state_proj",
    "action_in_proj",
    "action_time_mlp_in",
    "action_time_mlp_out",
    "action_out_proj",
}


@pytest.fixture
def batch(tiny_config, make_observation):
    g = torch.Generator().manual_seed(3)
    actions = torch.randn(2, tiny_config.horizon, tiny_config.action_dim, generator=g)
    labels = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
    obs = make_observation(views=VIEWS)
    return Pi0TrainingBatch(obs, actions, tiny_config.action_dim, camera_labels=labels)


def linear_names(model):
    return {n for n, m in model.named_modules() if isinstance(m, nn.Linear)}


def test_adapters_on_both_gemmas_and_the_action_heads_router_and_fusion_in_full(random_routed):
    # The wrist_state router has its own `state_proj`: it must not be taken for pi0's.
    model = random_routed(router="wrist_state")
    linears = linear_names(model)
    expected = {
        n for n in linears if n.startswith(("vlm.language_model.", "expert.")) or n in ACTION_HEADS
    }
    assert set(lora_targets(model)) == expected and "router.state_proj" in linears
    apply_pi0_lora(model, rank=4, verbose=False)
    modules = dict(model.named_modules())
    for name in expected:
        assert isinstance(modules[name], LoraLinear) and modules[name].r["default"] == 4, name
    for name in linears - expected:  # SigLIP, the projector, the router, the fusion
        assert not isinstance(modules[name], LoraLinear), name
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    for name in trainable:
        assert "lora_" in name or name.startswith(("router.", "fusion.")), name
    assert {n for n, _ in model.named_parameters() if n.startswith(("router.", "fusion."))} <= (
        trainable
    )
    frozen = {n for n, p in model.named_parameters() if not p.requires_grad}
    for part in ("vision_tower", "multi_modal_projector", "embed_tokens", "norm", "base_layer"):
        assert any(part in n for n in frozen), part
    assert not any("vision_tower" in n for n in trainable)


def test_the_adapted_model_starts_as_the_base_and_only_trainable_weights_move(
    random_routed, batch, noise
):
    model = random_routed()
    t = torch.tensor([0.8, 0.4])
    with torch.no_grad():
        before = model(batch.observation, noise, t)
    apply_pi0_lora(model, rank=4, verbose=False)
    with torch.no_grad():
        torch.testing.assert_close(model(batch.observation, noise, t), before)  # B starts at 0
    frozen = {n: p.detach().clone() for n, p in model.named_parameters() if not p.requires_grad}
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.SGD(trainable, lr=0.1)
    loss, _ = routed_pi0_loss(model, batch, noise=noise, t=t)
    loss.backward()
    # pi0 reads only the prefix's keys and values: the last VLM layer's queries, o_proj and MLP
    # never reach the loss (in LeRobot's pi0 too), every other adapter does.
    last = f"vlm.language_model.layers.{model.config.depth - 1}."
    unused = {f"{last}self_attn.{p}_proj" for p in "qo"} | {
        f"{last}mlp.{p}_proj" for p in ("gate", "up", "down")
    }
    for name, param in model.named_parameters():
        if "lora_B" in name:
            reaches = name.split(".lora_B")[0] not in unused
            assert (param.grad is not None and bool(param.grad.any())) == reaches, name
    assert model.router.mlp[-1].weight.grad is not None
    optimizer.step()
    for name, param in model.named_parameters():
        if name in frozen:
            assert torch.equal(param, frozen[name]), name


def test_merged_adapters_give_the_same_model_in_lerobots_layout(
    random_routed, batch, noise, tmp_path
):
    model = random_routed()
    apply_pi0_lora(model, rank=4, verbose=False)
    with torch.no_grad():
        for name, param in model.named_parameters():
            if "lora_B" in name:
                param.normal_(0, 0.1)  # as after training
        adapted = model.sample_actions(batch.observation, noise)
    merge_pi0_lora(model)
    assert model.lora is None
    assert not any(isinstance(m, LoraLinear) for m in model.modules())
    assert all(p.requires_grad for p in model.parameters())
    with torch.no_grad():
        torch.testing.assert_close(model.sample_actions(batch.observation, noise), adapted)
    path = tmp_path / "merged.safetensors"
    save_pi0(model, path)
    config = model.config
    loaded = load_pi0(path, horizon=config.horizon, vision_heads=config.vision_heads)
    assert isinstance(loaded, RoutedPi0Model)
    with torch.no_grad():
        torch.testing.assert_close(loaded.eval().sample_actions(batch.observation, noise), adapted)


def test_bad_lora_calls_are_refused(random_routed):
    model = random_routed()
    with pytest.raises(InvalidValueError, match="rank=0"):
        apply_pi0_lora(model, rank=0)
    with pytest.raises(InvalidValueError, match="no LoRA adapters"):
        merge_pi0_lora(model)
    apply_pi0_lora(model, rank=2, verbose=False)
    with pytest.raises(InvalidValueError, match="already has LoRA"):
        apply_pi0_lora(model)
