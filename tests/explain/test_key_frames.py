"""The key-frame picker of the attention figure spans the phases of an episode."""

import numpy as np
import pytest

from selvla.eval.explain_figure import pick_key_frames

VALVE = ("approaching", "adjusting", "grasping", "rotating", "releasing", "lifting",
         "transporting", "pressing")  # fmt: skip
PICK = ("approaching", "adjusting", "grasping", "lifting", "transporting", "placing",
        "releasing")  # fmt: skip


def episode(phases: tuple[str, ...], lengths: list[int]) -> np.ndarray:
    return np.repeat(np.array(phases), lengths)


def check_frames(frames: np.ndarray, length: int, count: int = 9) -> None:
    assert len(frames) == min(count, length)
    assert np.all(np.diff(frames) > 0), "sorted and distinct"
    assert frames.min() >= 0 and frames.max() < length


def test_every_phase_of_a_valve_episode_gets_a_frame():
    lengths = [24, 40, 10, 18, 6, 12, 30, 45]  # 185 steps, phases of 6..45 steps
    phases = episode(VALVE, lengths)
    frames = pick_key_frames(phases)
    check_frames(frames, len(phases))
    assert set(phases[frames]) == set(VALVE)
    # the ninth frame goes to the phase with the most steps per frame (pressing, 45)
    assert list(phases[frames]).count("pressing") == 2


def test_a_one_step_phase_is_not_missed():
    lengths = [30, 1, 30, 1, 30, 1, 30, 1]
    phases = episode(VALVE, lengths)
    frames = pick_key_frames(phases)
    check_frames(frames, len(phases))
    assert set(phases[frames]) == set(VALVE)


def test_two_objects_in_turn_cover_every_phase_and_both_objects():
    lengths = [15, 10, 8, 10, 20, 8, 5] * 2  # the battery task's phases, twice
    phases = episode(PICK + PICK, lengths)
    frames = pick_key_frames(phases)
    check_frames(frames, len(phases))
    assert set(phases[frames]) == set(PICK)
    half = sum(lengths) // 2
    assert (frames < half).any() and (frames >= half).any()


def test_more_phases_than_frames_keeps_the_longest():
    phases = episode(VALVE, [5, 50, 5, 50, 5, 50, 5, 50])
    frames = pick_key_frames(phases, count=4)
    check_frames(frames, len(phases), count=4)
    assert set(phases[frames]) == {"adjusting", "rotating", "lifting", "pressing"}


@pytest.mark.parametrize("length", [1, 5, 9])
def test_a_short_episode_gives_every_frame(length):
    np.testing.assert_array_equal(pick_key_frames(["approaching"] * length), np.arange(length))


def test_one_phase_is_spread_evenly():
    frames = pick_key_frames(["approaching"] * 90)
    np.testing.assert_array_equal(frames, np.arange(5, 90, 10))
