"""pi0 checkpoints in LeRobot's two key layouts: names, round trips, dtypes and errors.

The expected key names are written out here from LeRobot 0.6.2's PI0Pytorch, apart from the
library's own mapping, so that a change to the mapping cannot silently change the layout.
"""

import pytest
import torch
from checkpoint_files import reload, saved
from safetensors.torch import load_file, save_file

from selvla.core.errors import CheckpointError
from selvla.model.pi0 import (
    HUB,
    LEROBOT,
    PI0_SIZES,
    Pi0Model,
    config_from_shapes,
    load_state_dict,
)
from selvla.model.pi0.checkpoint_layout import lerobot_name

VISION = "paligemma_with_expert.paligemma.model.vision_tower.vision_model."
LANGUAGE = "paligemma_with_expert.paligemma.model.language_model."
EXPERT = "paligemma_with_expert.gemma_expert.model."
EMBEDDING = LANGUAGE + "embed_tokens.weight"
TEXT_HEAD = "paligemma_with_expert.paligemma.lm_head.weight"
EXPERT_HEAD = "paligemma_with_expert.gemma_expert.lm_head.weight"
PROJECTOR = "paligemma_with_expert.paligemma.model.multi_modal_projector.linear"
SIGLIP_LAYER = ("layer_norm1", "layer_norm2", "mlp.fc1", "mlp.fc2", "self_attn.q_proj")
SIGLIP_LAYER += ("self_attn.k_proj", "self_attn.v_proj", "self_attn.out_proj")
GEMMA_LAYER = ("input_layernorm", "post_attention_layernorm", "mlp.gate_proj", "mlp.up_proj")
GEMMA_LAYER += ("mlp.down_proj", "self_attn.q_proj", "self_attn.k_proj", "self_attn.v_proj")
GEMMA_LAYER += ("self_attn.o_proj",)
PROJECTIONS = ("state_proj", "action_in_proj", "action_out_proj")
PROJECTIONS += ("action_time_mlp_in", "action_time_mlp_out")
BOTH = ("weight", "bias")


def pi0_names(config):
    """Every tensor name of LeRobot's PI0Pytorch at `config`'s depths, heads included."""
    names = {f"{VISION}embeddings.patch_embedding.{p}" for p in BOTH}
    names |= {f"{VISION}embeddings.position_embedding.weight"}
    names |= {f"{VISION}post_layernorm.{p}" for p in BOTH}
    for i in range(config.vision_depth):
        names |= {f"{VISION}encoder.layers.{i}.{m}.{p}" for m in SIGLIP_LAYER for p in BOTH}
    names |= {f"{PROJECTOR}.{p}" for p in BOTH}
    for gemma in (LANGUAGE, EXPERT):
        names |= {f"{gemma}layers.{i}.{m}.weight" for i in range(config.depth) for m in GEMMA_LAYER}
        names.add(f"{gemma}norm.weight")
    names |= {f"{m}.{p}" for m in PROJECTIONS for p in BOTH}
    return names | {EMBEDDING, TEXT_HEAD, EXPERT_HEAD}


def outputs(model, obs, noise):
    with torch.no_grad():
        return model(obs, noise, torch.tensor([0.7, 0.2])), model.sample_actions(obs, noise)


def test_the_lerobot_layout_prefixes_every_name_with_model(tiny_model, tiny_config, tmp_path):
    keys = set(load_file(saved(tiny_model, tmp_path, LEROBOT)))
    assert keys == {"model." + name for name in pi0_names(tiny_config)}


def test_the_hub_layout_keeps_the_embedding_as_lm_head_only(tiny_model, tiny_config, tmp_path):
    tensors = load_file(saved(tiny_model, tmp_path, HUB))
    assert set(tensors) == pi0_names(tiny_config) - {EMBEDDING}
    assert torch.equal(tensors[TEXT_HEAD], tiny_model.vlm.language_model.embed_tokens.weight)
    assert not tensors[EXPERT_HEAD].any()  # pi0 never reads it; zeros keep LeRobot's strict load


@pytest.mark.parametrize("kind", [LEROBOT, HUB])
def test_a_round_trip_keeps_sizes_and_outputs(
    tiny_model, tiny_config, make_observation, noise, tmp_path, kind
):
    loaded = reload(saved(tiny_model, tmp_path, kind), tiny_config)
    assert loaded.config == tiny_config  # every size but the heads and horizon read from shapes
    obs = make_observation()
    pairs = zip(outputs(tiny_model, obs, noise), outputs(loaded.eval(), obs, noise), strict=True)
    assert all(torch.equal(ours, theirs) for ours, theirs in pairs)


def test_the_hub_time_mlp_names_load_as_the_action_time_mlp(
    tiny_model, tiny_config, make_observation, noise, tmp_path
):
    path = saved(tiny_model, tmp_path, HUB)
    tensors = {k.replace("action_time_mlp_", "time_mlp_"): v for k, v in load_file(path).items()}
    save_file(tensors, path)
    loaded = reload(path, tiny_config).eval()
    obs = make_observation()
    assert torch.equal(outputs(loaded, obs, noise)[1], outputs(tiny_model, obs, noise)[1])


def test_a_lerobot_file_with_only_the_tied_head_reads_it_as_the_embedding(
    tiny_model, tiny_config, tmp_path
):
    path = saved(tiny_model, tmp_path, LEROBOT)
    tensors = load_file(path)
    del tensors["model." + EMBEDDING]
    save_file(tensors, path)
    loaded = reload(path, tiny_config)
    embedding = tiny_model.vlm.language_model.embed_tokens.weight
    assert torch.equal(loaded.vlm.language_model.embed_tokens.weight, embedding)


def test_loading_casts_to_the_requested_dtype(tiny_model, tiny_config, tmp_path):
    loaded = reload(saved(tiny_model, tmp_path, HUB), tiny_config, dtype=torch.bfloat16)
    assert {p.dtype for p in loaded.parameters()} == {torch.bfloat16}
    ours = tiny_model.state_proj.weight.to(torch.bfloat16)
    assert torch.equal(loaded.state_proj.weight, ours)


def lerobot_tensors(model, tmp_path):
    return load_file(saved(model, tmp_path, LEROBOT))


def test_a_missing_key_is_named(tiny_model, fresh_model, tmp_path):
    tensors = lerobot_tensors(tiny_model, tmp_path)
    key = f"model.{EXPERT}layers.1.mlp.down_proj.weight"
    del tensors[key]
    with pytest.raises(CheckpointError, match=f"lacks 1 pi0 tensor.*{key}"):
        load_state_dict(fresh_model, tensors, "test")


def test_a_missing_size_key_is_named_as_the_file_spells_it(tiny_model, tiny_config, tmp_path):
    path = saved(tiny_model, tmp_path, LEROBOT)
    tensors = load_file(path)
    del tensors["model.state_proj.weight"]
    save_file(tensors, path)
    with pytest.raises(CheckpointError, match=r"lacks 'model\.state_proj\.weight', which gives"):
        reload(path, tiny_config)


def test_an_unexpected_key_is_named_with_the_closest_valid_one(tiny_model, fresh_model, tmp_path):
    tensors = lerobot_tensors(tiny_model, tmp_path)
    tensors["model.state_projection.weight"] = tensors["model.state_proj.weight"]
    with pytest.raises(
        CheckpointError,
        match=r"'model\.state_projection\.weight'; did you mean 'model\.state_proj\.",
    ):
        load_state_dict(fresh_model, tensors, "test")


def test_a_shape_mismatch_is_named(tiny_model, fresh_model, tmp_path):
    tensors = lerobot_tensors(tiny_model, tmp_path)
    key = f"model.{LANGUAGE}layers.1.mlp.gate_proj.weight"
    tensors[key] = tensors[key][:-1]
    with pytest.raises(CheckpointError, match=rf"{key}' has shape \[63, 32\].*expects \[64, 32\]"):
        load_state_dict(fresh_model, tensors, "test")


def test_a_file_mixing_the_layouts_is_refused(tiny_model, fresh_model, tmp_path):
    tensors = lerobot_tensors(tiny_model, tmp_path)
    tensors["state_proj.bias"] = tensors.pop("model.state_proj.bias")
    with pytest.raises(CheckpointError, match=r"mixes LeRobot's two layouts.*'state_proj\.bias'"):
        load_state_dict(fresh_model, tensors, "test")


def test_a_failed_load_leaves_the_model_untouched(tiny_model, fresh_model, tmp_path):
    before = {k: v.clone() for k, v in fresh_model.state_dict().items()}
    tensors = lerobot_tensors(tiny_model, tmp_path)
    tensors["model.extra"] = torch.zeros(1)
    with pytest.raises(CheckpointError):
        load_state_dict(fresh_model, tensors, "test")
    assert all(torch.equal(v, before[k]) for k, v in fresh_model.state_dict().items())


def test_pi0s_own_sizes_are_read_from_its_shapes():
    with torch.device("meta"):  # 3.2B parameters, no memory
        model = Pi0Model(PI0_SIZES["pi0"])
    shapes = {"model." + lerobot_name(k): tuple(v.shape) for k, v in model.state_dict().items()}
    assert config_from_shapes(shapes, "pi0 on meta") == PI0_SIZES["pi0"]
