"""Tiny random pi0 models and observations, shared by the pi0 tests."""

import dataclasses

import pytest
import torch

from selvla.model.pi0 import PI0_SIZES, Pi0Model, Pi0Observation, Pi0RoutingConfig, RoutedPi0Model

BATCH = 2
VIEWS = 2
PROMPT = 5


def randomize(model, seed: int = 0):
    """Every parameter ~ N(0, 0.3²): far from transformers' init (norm weights 0, std 0.02), so a
    token that reaches another moves it by much more than round-off."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.3)
    return model.eval()


@pytest.fixture(scope="session")
def tiny_config():

    return PI0_SIZES["tiny"]


@pytest.fixture(scope="session")
def tiny_model(tiny_config):
    """Shared and read-only: a test that changes weights takes `fresh_model`."""

    return randomize(Pi0Model(tiny_config))


@pytest.fixture
def fresh_model(tiny_config):
    """A tiny random model of the test's own, seeded apart from `tiny_model`."""

    return randomize(Pi0Model(tiny_config), seed=1)


@pytest.fixture
def make_observation(tiny_config):
    """(seed, views) → an observation of BATCH samples, `views` views (VIEWS unless given) and
    PROMPT tokens, all valid."""

    def make(seed: int = 0, views: int = VIEWS):
        g = torch.Generator().manual_seed(seed)
        c = tiny_config
        return Pi0Observation(
            images=torch.rand(BATCH, views, 3, c.image_size, c.image_size, generator=g) * 2 - 1,
            image_masks=torch.ones(BATCH, views, dtype=torch.bool),
            tokens=torch.randint(0, c.vocab_size, (BATCH, PROMPT), generator=g),
            token_mask=torch.ones(BATCH, PROMPT, dtype=torch.bool),
            state=torch.randn(BATCH, c.state_dim, generator=g),
        )

    return make


@pytest.fixture
def noise(tiny_config):
    """[BATCH, H, A] standard normal."""
    g = torch.Generator().manual_seed(1)
    return torch.randn(BATCH, tiny_config.horizon, tiny_config.action_dim, generator=g)


@pytest.fixture(scope="session")
def tiny_routing():
    """The paper's routing (four views, wrist anchor, softmax) with a tiny router."""
    return Pi0RoutingConfig(router_hidden=16)


@pytest.fixture
def random_routed(tiny_config, tiny_routing):
    """(seed, **routing fields) → a routed tiny pi0 with every parameter random, the fusion's
    routed columns included (its init would hide the routed views)."""

    def make(seed: int = 2, **routing):
        routed = RoutedPi0Model(tiny_config, dataclasses.replace(tiny_routing, **routing))
        return randomize(routed, seed)

    return make
