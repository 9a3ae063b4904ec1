import pytest

from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.train.config import (
    LABEL_PRESETS,
    RECIPE_EMA_DECAY,
    RECIPE_POLICY,
    TABLE1_POLICIES,
    TRAIN_PRESETS,
    train_config,
)
from selvla.train.schedule import warmup_cosine


def test_every_table1_column_and_label_source_is_a_preset():
    for name in TABLE1_POLICIES:
        assert name in TRAIN_PRESETS
    for labels in LABEL_PRESETS:
        assert f"router_wrist_prompt_{labels}" in TRAIN_PRESETS


@pytest.mark.parametrize("name", list(TRAIN_PRESETS))
def test_presets_resolve_to_a_policy_config(name):
    config = train_config(name)
    policy = config.policy_config()
    assert policy.routing_loss_weight == config.routing_loss_weight
    assert (config.label_source is None) == (not policy.has_router or config.labels == "no_labels")


def test_no_labels_means_lambda_zero():
    config = train_config("router_wrist_prompt", labels="no_labels")
    assert config.routing_loss_weight == 0.0 and config.label_source is None


def test_baselines_read_no_labels():
    assert train_config("static_multimodal").label_source is None
    assert train_config("rgb_only").policy_config().views == ("wrist", "external")


def test_typos_get_the_closest_name():
    with pytest.raises(UnknownNameError, match="did you mean 'router_wrist_prompt'"):
        train_config("router_wrist_promt")
    with pytest.raises(UnknownNameError, match="did you mean 'oracle_labels'"):
        train_config("router_wrist_prompt", labels="oracle_label")
    with pytest.raises(UnknownNameError, match="did you mean 'steps'"):
        train_config("router_wrist_prompt", step=3)


def test_bad_values_are_named():
    with pytest.raises(InvalidValueError, match="steps=0"):
        train_config("rgb_only", steps=0)
    with pytest.raises(InvalidValueError, match="ema_decay"):
        train_config("rgb_only", ema_decay=1.5)


def test_round_trip_through_json():
    from selvla.train.config import TrainConfig

    config = train_config("router_wrist_prompt_sigmoid", steps=7)
    assert TrainConfig.from_dict(config.to_dict()) == config


def test_schedule_warms_up_then_decays_to_the_floor():
    kw = dict(warmup_steps=10, total_steps=110, min_ratio=0.1)
    assert warmup_cosine(0, **kw) == pytest.approx(0.1)
    assert warmup_cosine(9, **kw) == pytest.approx(1.0)
    assert warmup_cosine(60, **kw) == pytest.approx(0.55)
    assert warmup_cosine(110, **kw) == pytest.approx(0.1)


def test_every_policy_preset_with_a_router_is_routed():
    from selvla.model.config import POLICY_PRESETS
    from selvla.train.config import ROUTED_POLICIES

    routed = {name for name, policy in POLICY_PRESETS.items() if policy.has_router}
    assert set(ROUTED_POLICIES) == routed
    # the hand-written list this replaced, and the router's ceiling, which reads labels too
    assert set(ROUTED_POLICIES) == {
        "router_wrist_prompt",
        "router_wrist_state",
        "router_external_prompt",
        "privileged_router",
    }
    for name, config in TRAIN_PRESETS.items():
        if config.policy_config().has_router:
            assert config.policy in ROUTED_POLICIES, name
            assert config.routing_loss_weight > 0 or config.labels == "no_labels", name


@pytest.mark.parametrize("name", sorted(TRAIN_PRESETS))
def test_every_preset_trains_the_competence_recipe(name):
    config = TRAIN_PRESETS[name]
    policy = config.policy_config()
    assert config.ema_decay == RECIPE_EMA_DECAY == 0.999
    assert (policy.delta_actions, policy.previous_action) == (True, True)
    assert (policy.noise_temperature, policy.flow_samples) == (0.5, 4)


def test_policy_overrides_are_merged_into_the_presets_not_replacing_them():
    config = train_config("router_wrist_prompt_sigmoid", policy_overrides={"random_shift": 4})
    assert config.policy_overrides == {
        **RECIPE_POLICY,
        "router_activation": "sigmoid",
        "random_shift": 4,
    }
    undone = train_config("privileged", policy_overrides={"delta_actions": False})
    assert not undone.policy_config().delta_actions and undone.policy_config().previous_action


def test_a_pi0_run_takes_the_preset_without_the_recipe():
    pi0 = {"size": "pi0", "init_from_pi0": "pi0.safetensors", "tokenizer": "tok"}
    config = train_config("router_wrist_prompt_sigmoid", **pi0)
    assert config.ema_decay == 0.0
    assert config.policy_overrides == {"router_activation": "sigmoid"}
    assert train_config("router_wrist_prompt", ema_decay=0.99, **pi0).ema_decay == 0.99
