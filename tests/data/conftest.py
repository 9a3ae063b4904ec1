"""A finished 3-episode dataset (two tasks, 16 px gradients) shared by the data tests."""

import pytest

from synthetic import make_episodes, write_dataset

TASKS = ["battery_sorting", "battery_sorting", "wire_selection"]
LENGTHS = [20, 7, 13]


@pytest.fixture(scope="session")
def episodes():
    return make_episodes(LENGTHS, TASKS)


@pytest.fixture(scope="session")
def dataset_root(tmp_path_factory, episodes):
    """A finished 3-episode dataset; tests must not modify it (copy it first)."""
    return write_dataset(tmp_path_factory.mktemp("data") / "ds", episodes)
