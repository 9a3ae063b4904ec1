"""A tiny untrained policy served from a background thread on 127.0.0.1, for the server tests.

Every server binds port 0 (a free port) on the loopback address and stops when its test ends.
"""

import pytest
import torch
from serve_fakes import CountingPolicy

from selvla.model import policy_config
from selvla.model.profiling import synthetic_normalizer
from selvla.serve import PolicyServer, ServeSettings, server_metadata


@pytest.fixture(scope="session")
def tiny_policy():
    torch.manual_seed(0)
    config = policy_config("router_wrist_prompt", size="tiny", horizon=4)
    return CountingPolicy(config, synthetic_normalizer()).eval()


@pytest.fixture
def start_server(tiny_policy):
    """start_server(**settings) → (server, url); stopped at the end of the test."""
    stack = []

    def start(**fields):
        settings = ServeSettings(**{"port": 0, **fields})
        server = PolicyServer(tiny_policy, settings, server_metadata(tiny_policy, settings))
        running = server.running()
        url = running.__enter__()
        stack.append(running)
        return server, url

    yield start
    for running in reversed(stack):
        running.__exit__(None, None, None)
