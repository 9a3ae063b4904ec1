"""Routed-pi0 checkpoints: a LeRobot pi0 file loads into the routed model (router and fusion at
their init), a routed file round-trips with its routing config, and every other key stays
strictly checked.

The router's and the fusion's tensor names are written out here from `CameraRouter` (prompt
attention pooling, then LayerNorm, Linear, GELU, Linear) and `GatedChannelFusion` (γ, projection).
"""

import dataclasses

import pytest
import torch
from checkpoint_files import reload, saved
from safetensors.torch import load_file, save_file

from selvla.core.errors import CheckpointError, UnknownNameError
from selvla.model.pi0 import (
    HUB,
    LEROBOT,
    Pi0Model,
    Pi0RoutingConfig,
    RoutedPi0Model,
    load_state_dict,
)

ROUTING = Pi0RoutingConfig(router_hidden=16)
ROUTING_NAMES = {"fusion.gamma", "fusion.project.weight", "fusion.project.bias"}
ROUTING_NAMES |= {f"router.prompt_pool.scores.{p}" for p in ("weight", "bias")}
ROUTING_NAMES |= {f"router.mlp.{i}.{p}" for i in (0, 1, 3) for p in ("weight", "bias")}


def same_tensors(a, b, names):
    state_a, state_b = a.state_dict(), b.state_dict()
    return all(torch.equal(state_a[n], state_b[n]) for n in names)


@pytest.fixture
def routed(random_routed):
    """Every parameter random, routed with non-default settings that the file must keep."""
    return random_routed(router_activation="sigmoid", skip_threshold=0.2)


@pytest.mark.parametrize("kind", [LEROBOT, HUB])
def test_a_lerobot_pi0_file_loads_into_the_routed_model(tiny_model, tiny_config, tmp_path, kind):
    model = reload(saved(tiny_model, tmp_path, kind), tiny_config, routing=ROUTING)
    assert isinstance(model, RoutedPi0Model) and model.routing == ROUTING
    assert same_tensors(model, tiny_model, tiny_model.state_dict())
    width = tiny_config.width
    identity = torch.cat([torch.eye(width), torch.zeros(width, 3 * width)], dim=1)
    assert torch.equal(model.fusion.project.weight, identity)  # the pass-through init
    assert not model.fusion.project.bias.any()
    assert torch.equal(model.fusion.gamma, torch.ones(3, width))


def test_a_lerobot_pi0_file_loads_as_plain_pi0_without_routing(tiny_model, tiny_config, tmp_path):
    assert type(reload(saved(tiny_model, tmp_path), tiny_config)) is Pi0Model


@pytest.mark.parametrize("kind", [LEROBOT, HUB])
def test_a_routed_file_adds_exactly_the_router_and_fusion_tensors(
    tiny_model, routed, tmp_path, kind
):
    plain = set(load_file(saved(tiny_model, tmp_path / "plain", kind)))
    keys = set(load_file(saved(routed, tmp_path, kind)))
    prefix = "model." if kind == LEROBOT else ""
    assert keys - plain == {prefix + name for name in ROUTING_NAMES}
    assert plain <= keys


@pytest.mark.parametrize("kind", [LEROBOT, HUB])
def test_a_routed_file_round_trips_with_its_routing(
    routed, tiny_config, make_observation, noise, tmp_path, kind
):
    loaded = reload(saved(routed, tmp_path, kind), tiny_config)
    assert isinstance(loaded, RoutedPi0Model)
    assert loaded.routing == routed.routing  # read from the file's metadata
    assert same_tensors(loaded, routed, routed.state_dict())
    obs = make_observation(views=len(ROUTING.views))
    chunk = loaded.eval().sample_actions(obs, noise)
    assert torch.equal(chunk, routed.eval().sample_actions(obs, noise))


def test_a_routing_passed_to_the_loader_wins_over_the_files(routed, tiny_config, tmp_path):
    lower = dataclasses.replace(routed.routing, skip_threshold=0.05)
    assert reload(saved(routed, tmp_path), tiny_config, routing=lower).routing == lower


def test_a_routed_file_lacking_one_router_tensor_is_refused(routed, tiny_config, tmp_path):
    tensors = load_file(saved(routed, tmp_path))
    del tensors["model.router.mlp.3.bias"]
    fresh = RoutedPi0Model(tiny_config, routed.routing)
    with pytest.raises(CheckpointError, match=r"lacks 1 pi0 tensor.*'model\.router\.mlp\.3\.bias'"):
        load_state_dict(fresh, tensors, "test")


def test_other_keys_are_still_checked_when_the_router_starts_from_init(
    tiny_model, tiny_config, tmp_path
):
    tensors = load_file(saved(tiny_model, tmp_path))
    tensors["model.state_projection.weight"] = tensors.pop("model.state_proj.weight")
    fresh = RoutedPi0Model(tiny_config, ROUTING)
    with pytest.raises(CheckpointError, match=r"lacks 1 pi0 tensor.*'model\.state_proj\.weight'"):
        load_state_dict(fresh, tensors, "test")


def test_a_routed_file_into_a_plain_pi0_is_refused(routed, fresh_model, tmp_path):
    tensors = load_file(saved(routed, tmp_path))
    unread = r"11 tensor\(s\) no pi0 module reads: 'model\.fusion"
    with pytest.raises(CheckpointError, match=unread):
        load_state_dict(fresh_model, tensors, "test")


def test_a_router_of_another_shape_is_named(routed, tiny_config, tmp_path):
    three_views = dataclasses.replace(routed.routing, views=("wrist", "external", "thermal"))
    wrong = r"'model\.(router|fusion)\.[\w.]+' has shape \[3, \d+\], the model expects \[2, "
    with pytest.raises(CheckpointError, match=wrong):
        reload(saved(routed, tmp_path), tiny_config, routing=three_views)


def test_router_tensors_without_routing_metadata_are_refused(routed, tiny_config, tmp_path):
    path = saved(routed, tmp_path)
    save_file(load_file(path), path)  # the same tensors, no metadata
    with pytest.raises(CheckpointError, match=r"no 'selvla\.pi0_routing' metadata; pass routing="):
        reload(path, tiny_config)
    assert reload(path, tiny_config, routing=routed.routing).routing == routed.routing


def test_the_routing_config_round_trips_and_names_a_typo():
    routing = Pi0RoutingConfig(router="wrist_state", router_activation="sigmoid")
    assert Pi0RoutingConfig.from_dict(routing.to_dict()) == routing
    typo = {**routing.to_dict(), "skip_treshold": 0.1}
    with pytest.raises(UnknownNameError, match="did you mean 'skip_threshold'"):
        Pi0RoutingConfig.from_dict(typo)
    with pytest.raises(UnknownNameError, match="did you mean 'wrist_prompt'"):
        Pi0RoutingConfig(router="wrist_promt")
