import pytest
import torch

from selvla.core.constants import ACTION, CAMERA_LABELS
from selvla.model import Policy, policy_config
from selvla.model.profiling import (
    COMPONENTS,
    ComponentTimer,
    count_chunk_flops,
    meta_batch,
    meta_policy,
    synthetic_batch,
    synthetic_normalizer,
)


def obs_of(batch):
    return {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}


@pytest.mark.parametrize("name", ["static_multimodal", "router_wrist_prompt"])
def test_meta_flop_counts_equal_the_real_ones(name):
    config = policy_config(name, size="tiny", horizon=4)
    real = Policy(config, synthetic_normalizer()).eval()
    counted = count_chunk_flops(real, obs_of(synthetic_batch(config, 1)))
    on_meta = count_chunk_flops(meta_policy(config), obs_of(meta_batch(config)))
    assert counted == on_meta
    assert counted["total"] == sum(counted[c] for c in COMPONENTS)
    assert counted["encoder_calls"] == 4
    assert all(counted[c] > 0 for c in COMPONENTS if c != "router_gating" or "router" in name)


def test_skipped_views_remove_their_encoder_flops_and_nothing_else():
    config = policy_config("router_wrist_prompt", size="tiny", horizon=4)
    policy = Policy(config, synthetic_normalizer()).eval()
    full = count_chunk_flops(policy, obs_of(synthetic_batch(config, 1)))
    skipped = count_chunk_flops(
        policy, obs_of(synthetic_batch(config, 1, missing=("external", "tactile")))
    )
    assert skipped["encoder_calls"] == 2
    assert skipped["encoders"] * 4 == full["encoders"] * 2
    for component in ("router_gating", "backbone", "action_expert"):
        assert skipped[component] == full[component]


def test_routing_shrinks_the_backbone_prefix():
    flops = {
        name: count_chunk_flops(
            meta_policy(policy_config(name, size="tiny")),
            obs_of(meta_batch(policy_config(name, size="tiny"))),
        )
        for name in ("static_multimodal", "router_wrist_prompt")
    }
    assert flops["router_wrist_prompt"]["backbone"] < flops["static_multimodal"]["backbone"]
    assert flops["router_wrist_prompt"]["encoders"] == flops["static_multimodal"]["encoders"]


def test_the_timer_sees_every_component():
    config = policy_config("router_wrist_prompt", size="tiny", horizon=4)
    policy = Policy(config, synthetic_normalizer()).eval()
    obs = obs_of(synthetic_batch(config, 1))
    with ComponentTimer(policy) as timer:
        policy.predict_action_chunk(obs)
        first = timer.lap()
        second = timer.lap()
    assert set(first) == set(COMPONENTS) and all(first[c] > 0 for c in COMPONENTS)
    assert all(v == 0 for v in second.values())
    with torch.no_grad():
        policy.predict_action_chunk(obs)  # hooks are gone after the block
