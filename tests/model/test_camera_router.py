import pytest
import torch

from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.model.camera_router import CameraRouter, RouterConfig
from selvla.model.config import policy_config


def route(router, config, available, batch=4, generator=None):
    d = config.dims.width
    tokens = torch.randn(batch, config.dims.tokens_per_view, d, generator=generator)
    prompt = torch.randn(batch, 5, d, generator=generator)
    prompt_mask = torch.tensor([[True, True, True, False, False]] * batch)
    state = torch.randn(batch, config.state_dim, generator=generator)
    with torch.no_grad():
        return router(tokens, prompt, prompt_mask, state, available)


@pytest.mark.parametrize("inputs", ["wrist_prompt", "wrist_state", "external_prompt"])
def test_softmax_weights_sum_to_one_over_available_views(inputs, generator):
    config = policy_config("router_wrist_prompt", size="tiny", router=inputs)
    router = CameraRouter(config)
    available = torch.tensor(
        [[True, True, True], [True, False, True], [False, False, True], [False] * 3]
    )
    weights, logits = route(router, config, available, generator=generator)
    assert weights.shape == logits.shape == (4, 3)
    torch.testing.assert_close(weights[:3].sum(-1), torch.ones(3))
    assert (weights[~available] == 0).all()
    assert weights[2, 2] == pytest.approx(1.0)
    assert (weights[3] == 0).all()  # nothing available: all zeros, not NaN


def test_masked_softmax_is_the_renormalised_full_softmax():
    config = policy_config("router_wrist_prompt", size="tiny")
    router = CameraRouter(config)
    available = torch.tensor([[True, False, True]])
    every = torch.ones(1, 3, dtype=torch.bool)
    full, _ = route(router, config, every, batch=1, generator=torch.Generator().manual_seed(0))
    masked, _ = route(
        router, config, available, batch=1, generator=torch.Generator().manual_seed(0)
    )
    torch.testing.assert_close(masked, full * available / (full * available).sum())


def test_sigmoid_can_express_multi_hot_labels_and_softmax_cannot(generator):
    available = torch.ones(2, 3, dtype=torch.bool)
    for activation in ("sigmoid", "softmax"):
        config = policy_config("router_wrist_prompt", size="tiny", router_activation=activation)
        router = CameraRouter(config)
        with torch.no_grad():  # drive the logits to [+10, -10, +10] through the last bias
            router.mlp[-1].weight.zero_()
            router.mlp[-1].bias.copy_(torch.tensor([10.0, -10.0, 10.0]))
        weights, _ = route(router, config, available, batch=2, generator=generator)
        if activation == "sigmoid":
            assert ((weights >= 0.5) == torch.tensor([True, False, True])).all()
        else:
            assert weights[0, 0] == pytest.approx(0.5, abs=1e-4)  # [1, 0, 1] splits the mass


def test_temperature_sharpens_the_softmax(generator):
    sharp = policy_config("router_wrist_prompt", size="tiny", router_temperature=0.1)
    soft = policy_config("router_wrist_prompt", size="tiny", router_temperature=10.0)
    torch.manual_seed(0)
    r_sharp = CameraRouter(sharp)
    r_soft = CameraRouter(soft)
    r_soft.load_state_dict(r_sharp.state_dict())
    available = torch.ones(4, 3, dtype=torch.bool)
    w_sharp, _ = route(r_sharp, sharp, available, generator=torch.Generator().manual_seed(1))
    w_soft, _ = route(r_soft, soft, available, generator=torch.Generator().manual_seed(1))
    assert (w_sharp.max(-1).values > w_soft.max(-1).values).all()


@pytest.mark.parametrize("inputs", ["wrist_prompt", "wrist_state", "external_prompt"])
def test_a_router_config_builds_the_policys_router(inputs, generator):
    config = policy_config("router_wrist_prompt", size="tiny", router=inputs)
    torch.manual_seed(0)
    from_policy = CameraRouter(config)
    torch.manual_seed(0)
    from_router_config = CameraRouter(RouterConfig.of_policy(config))
    assert from_router_config.reads_view == from_policy.reads_view
    pairs = zip(
        from_policy.state_dict().items(), from_router_config.state_dict().items(), strict=True
    )
    assert all(ka == kb and torch.equal(a, b) for (ka, a), (kb, b) in pairs)


def test_a_router_config_names_a_wrong_input():
    with pytest.raises(UnknownNameError, match="did you mean 'wrist_prompt'"):
        RouterConfig(routed_views=("external",), width=8, hidden=8, inputs="wrist_promt")
    with pytest.raises(InvalidValueError, match="needs 'external' routed"):
        RouterConfig(routed_views=("thermal",), width=8, hidden=8, inputs="external_prompt")
