import dataclasses

import pytest

from selvla.core.constants import ROUTED_VIEWS, VIEWS
from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.model.config import POLICY_PRESETS, SIZES, PolicyConfig, policy_config


def test_every_preset_is_valid_and_named_after_its_key():
    assert set(POLICY_PRESETS) == {
        "rgb_only", "static_multimodal", "channel_concat",
        "router_wrist_prompt", "router_wrist_state", "router_external_prompt", "privileged",
        "privileged_router",
    }  # fmt: skip
    for name, config in POLICY_PRESETS.items():
        assert config.name == name
        assert config.size == "cpu"


def test_the_paper_preset_matches_the_paper():
    config = policy_config("router_wrist_prompt")
    assert config.views == VIEWS and config.routed_views == ROUTED_VIEWS
    assert config.router_activation == "softmax"
    assert config.routing_loss_weight == 0.1
    assert (config.focal_alpha, config.focal_gamma) == (0.25, 2.0)
    assert config.flow_steps == 10 and config.time_beta == (1.5, 1.0)


def test_baselines_change_one_thing_each():
    rgb, static, concat = (
        POLICY_PRESETS[n] for n in ("rgb_only", "static_multimodal", "channel_concat")
    )
    assert rgb.views == ("wrist", "external") and rgb.fusion == "sequence"
    assert dataclasses.replace(rgb, name="", views=VIEWS) == dataclasses.replace(static, name="")
    assert concat.fusion == "channel" and not concat.has_router


def test_a_typo_in_a_preset_or_field_gets_the_closest_name():
    with pytest.raises(UnknownNameError, match="did you mean 'router_wrist_prompt'"):
        policy_config("router_wrist_promt")
    with pytest.raises(UnknownNameError, match="did you mean 'horizon'"):
        policy_config("rgb_only", horizn=8)
    with pytest.raises(UnknownNameError, match="did you mean 'tiny'"):
        policy_config("rgb_only", size="tiy")


@pytest.mark.parametrize(
    "overrides",
    [
        {"router_temperature": 0.0},
        {"routing_loss_weight": -1.0},
        {"skip_threshold": 1.0},
        {"horizon": 0},
        {"noise_temperature": -0.1},
        {"noise_temperature": 1.5},
        {"flow_samples": 0},
        {"views": ("external", "thermal")},  # no anchor
        {"views": ("wrist", "wrist")},
        {"fusion": "sequence"},  # a router needs channel fusion
    ],
)
def test_invalid_values_are_rejected(overrides):
    with pytest.raises(InvalidValueError):
        policy_config("router_wrist_prompt", **overrides)


def test_config_round_trips_through_a_dict():
    config = policy_config("router_wrist_state", size="tiny", horizon=8)
    assert PolicyConfig.from_dict(config.to_dict()) == config


def test_sizes_give_whole_token_grids():
    assert SIZES["cpu"].tokens_per_view == 16  # 64 px / 16
    assert SIZES["pi0"].tokens_per_view == 256  # 224 px / 14
