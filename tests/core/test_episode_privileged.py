"""`Episode.privileged`: optional, float32[T, 1] of 0/1, and `validate` names it when wrong."""

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from synthetic import make_episode


def test_an_episode_without_the_hidden_variable_is_valid():
    episode = make_episode(5, seed=0)
    assert episode.privileged is None
    episode.validate()


def test_a_per_frame_hidden_variable_is_valid():
    episode = make_episode(5, seed=0)
    episode.privileged = np.ones((5, 1), np.float32)
    episode.validate()


@pytest.mark.parametrize(
    "privileged",
    [np.ones(5, np.float32), np.ones((4, 1), np.float32), np.ones((5, 1), np.float64)],
)
def test_a_wrong_shape_or_dtype_is_named(privileged):
    episode = make_episode(5, seed=0)
    episode.privileged = privileged
    with pytest.raises(InvalidValueError, match=r"episode privileged: expected float32\[5, 1\]"):
        episode.validate()


def test_a_value_other_than_0_or_1_is_refused():
    episode = make_episode(5, seed=0)
    episode.privileged = np.full((5, 1), 0.5, np.float32)
    with pytest.raises(InvalidValueError, match="hidden variable must be 0 or 1"):
        episode.validate()
