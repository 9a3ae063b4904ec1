"""The env's info carries the hidden variable at reset and every step, and `run_expert` records
it per frame: the input of the `privileged` skill-ceiling preset, and nothing else's."""

import numpy as np
import pytest

from selvla.core.constants import INFO_HIDDEN_VALUE
from selvla.sim import TASK_NAMES, make_env, run_expert


@pytest.mark.parametrize("name", TASK_NAMES)
@pytest.mark.parametrize("hidden", [0, 1])
def test_info_reports_the_hidden_variable_at_reset_and_after_each_step(name, hidden):
    env = make_env(name, image_size=16, views=())
    try:
        _, info = env.reset(seed=4, options={"hidden_value": hidden})
        assert info[INFO_HIDDEN_VALUE] == hidden == env.hidden_value
        assert isinstance(info[INFO_HIDDEN_VALUE], int)
        for _ in range(2):
            *_, info = env.step(env.expert_action())
            assert info[INFO_HIDDEN_VALUE] == hidden
    finally:
        env.close()


def test_run_expert_records_the_hidden_variable_of_every_frame():
    env = make_env("battery_sorting", image_size=16, views=())
    try:
        episode = run_expert("battery_sorting", seed=3, env=env)
        hidden = env.hidden_value
    finally:
        env.close()
    assert episode.privileged is not None
    assert episode.privileged.dtype == np.float32 and episode.privileged.shape == (len(episode), 1)
    np.testing.assert_array_equal(episode.privileged, hidden)
