"""Label statistics: lead, step, jumps and gripper disagreement, on hand-made labels and on a
dataset written to disk and read back."""

import numpy as np
import pytest

import synthetic
from selvla.core.constants import PHASES
from selvla.data.label_stats import (
    JUMP_RAD,
    dataset_label_statistics,
    episode_label_statistics,
    label_statistics,
)
from selvla.data.reader import DatasetReader

APPROACHING, GRASPING = PHASES.index("approaching"), PHASES.index("grasping")


def _arrays():
    """Two episodes of 3 frames: the labels lead the state by 0.01 rad on every joint, the
    second episode's wrist label jumps 0.5 rad once, and one frame opens on a closed gripper."""
    state = np.zeros((6, 7), dtype=np.float32)
    action = np.full((6, 7), 0.01, dtype=np.float32)
    action[:, 6] = 0.0
    action[5, 5] += 0.5  # the wrist label jumps
    action[3:, :5] += 2.0  # the second episode starts elsewhere: not a step of the first
    state[3:, :5] += 2.0
    state[4, 6] = 1.0  # gripper closed, label open
    phase = np.array([APPROACHING] * 4 + [GRASPING] * 2)
    episode = np.array([0, 0, 0, 1, 1, 1])
    return state, action, phase, episode


def test_lead_steps_jumps_and_gripper_disagreement():
    stats = label_statistics(*_arrays())
    assert stats["frames"] == 6 and stats["episodes"] == 2
    assert stats["phases"] == pytest.approx({"approaching": 4 / 6, "grasping": 2 / 6})
    assert stats["lead"]["joint_1"]["median"] == pytest.approx(0.01)
    assert stats["lead"]["joint_6"]["max"] == pytest.approx(0.51)
    # Steps within episodes only: 4 of them; the jump between episodes (2 rad) is not one.
    assert stats["step"]["joint_1"]["max"] == pytest.approx(0.0)
    assert stats["step"]["joint_6"]["max"] == pytest.approx(0.5)
    assert stats["step"]["joint_6"]["jumps"] == pytest.approx(1 / 4)
    assert stats["step"]["joint_1"]["jumps"] == 0.0
    assert stats["gripper"]["open_label_closed_state"] == pytest.approx(1 / 6)
    assert stats["gripper"]["closed_label_open_state"] == 0.0
    assert stats["gripper"]["open_label_closed_state_phases"] == {"grasping": 1.0}


def test_a_jump_is_a_step_larger_than_the_threshold():
    state, action, phase, episode = _arrays()
    action[5, 5] = action[4, 5] + JUMP_RAD * 0.99
    assert label_statistics(state, action, phase, episode)["step"]["joint_6"]["jumps"] == 0.0


def test_dataset_and_episodes_in_memory_give_the_same_statistics(tmp_path):
    episodes = synthetic.make_episodes(
        [5, 7, 4], ["battery_sorting", "valve_operation", "battery_sorting"], scale=0.3
    )
    root = synthetic.write_dataset(tmp_path / "data", episodes)
    from_disk = dataset_label_statistics(DatasetReader(root, cache_dir=None))
    in_memory = episode_label_statistics(episodes)
    assert set(from_disk) == {"battery_sorting", "valve_operation"}
    assert from_disk["battery_sorting"]["frames"] == 9
    assert from_disk["battery_sorting"]["episodes"] == 2
    assert from_disk == in_memory
