"""The env's info carries the episode's hidden variable and the privileged signal (the hidden
variable as a perfect sensor reports it now) at reset and every step, and `run_expert` records
the signal per frame: the input of the `privileged` skill-ceiling preset, and nothing else's."""

import numpy as np
import pytest

from selvla.core.constants import INFO_HIDDEN_VALUE, INFO_PRIVILEGED_SIGNAL, PHASES
from selvla.sim import TASK_NAMES, make_env, run_expert


@pytest.mark.parametrize("name", TASK_NAMES)
@pytest.mark.parametrize("hidden", [0, 1])
def test_info_reports_the_hidden_variable_at_reset_and_after_each_step(name, hidden):
    env = make_env(name, image_size=16, views=())
    try:
        _, info = env.reset(seed=4, options={"hidden_value": hidden})
        assert info[INFO_HIDDEN_VALUE] == hidden == env.hidden_value
        assert isinstance(info[INFO_HIDDEN_VALUE], int)
        assert info[INFO_PRIVILEGED_SIGNAL] == env.privileged_signal in (0, 1)
        for _ in range(2):
            *_, info = env.step(env.expert_action())
            assert info[INFO_HIDDEN_VALUE] == hidden
            assert info[INFO_PRIVILEGED_SIGNAL] == env.privileged_signal
    finally:
        env.close()


@pytest.mark.parametrize("name", ["wire_selection", "valve_operation"])
def test_where_nothing_moves_the_evidence_the_signal_is_the_episodes_bit(name):
    env = make_env(name, image_size=16, views=())
    try:
        episode = run_expert(name, seed=3, env=env)
        hidden = env.hidden_value
    finally:
        env.close()
    assert episode.privileged is not None
    assert episode.privileged.dtype == np.float32 and episode.privileged.shape == (len(episode), 1)
    np.testing.assert_array_equal(episode.privileged, hidden)


def test_the_battery_signal_is_whether_the_battery_being_handled_is_hot():
    # The expert picks the left battery, then the right: while it lifts and carries the first
    # the signal is the episode's bit (is the left one hot), for the second its opposite.
    seen = set()
    for seed in (0, 2):
        env = make_env("battery_sorting", image_size=16, views=())
        try:
            episode = run_expert("battery_sorting", seed=seed, env=env)
            hidden = env.hidden_value
        finally:
            env.close()
        seen.add(hidden)
        assert all(episode.success.values())
        signal, phase = episode.privileged[:, 0], episode.phase
        lifting = np.flatnonzero(phase == PHASES.index("lifting"))
        first, second = lifting[lifting < len(phase) // 2], lifting[lifting >= len(phase) // 2]
        assert len(first) and len(second)
        np.testing.assert_array_equal(signal[first], hidden)
        np.testing.assert_array_equal(signal[second], 1 - hidden)
    assert seen == {0, 1}
