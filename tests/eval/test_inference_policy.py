"""The policies the evaluator runs satisfy the inference interface, for mypy and at runtime."""

from eval_fakes import FakePolicy

from selvla.core.inference import ConfiguredPolicy, InferencePolicy
from selvla.model import Policy, policy_config
from selvla.model.profiling import synthetic_normalizer


def test_policy_is_a_configured_inference_policy() -> None:
    config = policy_config("router_wrist_prompt", size="tiny", horizon=4)
    policy: ConfiguredPolicy = Policy(config, synthetic_normalizer())
    assert isinstance(policy, InferencePolicy) and isinstance(policy, ConfiguredPolicy)
    assert policy.config.views == config.views and policy.config.horizon == 4


def test_the_fake_policy_is_an_inference_policy() -> None:
    policy: InferencePolicy = FakePolicy()
    assert isinstance(policy, InferencePolicy)
    assert not isinstance(
        policy, ConfiguredPolicy
    )  # it exposes no config; the evaluator needs none
