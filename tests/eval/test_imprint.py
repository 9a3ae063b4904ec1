"""The tactile imprint measure: pressed rows, moving them, the expert's carried wires."""

import numpy as np
import pytest

from selvla.eval import imprint


def test_a_band_is_the_pressed_rows_and_their_mean_row():
    press = np.zeros((64, 64), np.float32)
    assert imprint.band(press) is None
    press[10:18, 5:40] = 0.2
    assert imprint.band(press) == (8, 13.5)


def test_moving_a_band_puts_its_centre_on_the_target_row():
    image = np.zeros((64, 64, 3), np.uint8)
    image[10:18] = 200
    moved = imprint.moved_rows(image, 13.5, 30.5)
    rows = np.flatnonzero(moved[..., 0].max(axis=1))
    assert rows.mean() == 30.5 and len(rows) == 8


@pytest.mark.slow
def test_the_expert_carries_a_thin_and_a_thick_wire_to_their_bins():
    found = imprint.expert_imprints(range(50_000, 50_001), image_size=64)
    summary = found.summary()
    assert summary["thin"]["frames"] > 0 and summary["thick"]["frames"] > 0
    assert summary["thick"]["rows"]["mean"] > summary["thin"]["rows"]["mean"]
    assert summary["places"]["target"] == 2 and summary["wrong_bin"]["successes"] == 0
    assert 0 < found.centre_row() < 64


def test_a_policy_carries_in_closed_loop_and_every_episode_is_scored(tiny_run):
    from selvla.model import Policy
    from selvla.train.run_folder import policy_dir

    policy = Policy.from_pretrained(policy_dir(tiny_run)).eval()
    found = imprint.policy_imprints(policy, [300_000, 300_001], move_to=30.5, max_steps=3)
    assert len(found.places) == 4  # two wires per episode, wherever they are
    assert found.summary()["thin"]["frames"] == 0  # three steps carry nothing
