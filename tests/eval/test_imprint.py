"""The tactile imprint measure: pressed rows, moving them, the expert's carried wires."""

import numpy as np
import pytest

from selvla.eval import imprint


def test_a_band_is_the_pressed_rows_and_their_mean_row():
    press = np.zeros((64, 64), np.float32)
    assert imprint.band(press) is None
    press[10:18, 5:40] = 0.2
    assert imprint.band(press) == (8, 8.0, 13.5, False)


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
    assert [c.kind for c in found.carries] in (["thin", "thick"], ["thick", "thin"])
    assert all(k["carries"] == 1 for k in summary["by_place"]["target"].values())
    assert summary["width_auc"] == 1.0
    assert 0 < found.centre_row() < 64


def test_a_policy_carries_in_closed_loop_and_every_episode_is_scored(tiny_run):
    from selvla.model import Policy
    from selvla.train.run_folder import policy_dir

    policy = Policy.from_pretrained(policy_dir(tiny_run)).eval()
    found = imprint.policy_imprints(policy, [300_000, 300_001], move_to=30.5, max_steps=3)
    assert len(found.places) == 4  # two wires per episode, wherever they are
    assert found.summary()["thin"]["frames"] == 0  # three steps carry nothing


def test_a_wire_lying_aslant_covers_more_rows_and_keeps_its_width():
    press = np.zeros((64, 64), np.float32)
    for column in range(64):
        top = 20 + column // 8  # one row lower every 8 columns
        press[top : top + 8, column] = 0.2
    found = imprint.band(press)
    assert found.rows == 15 and found.width == 8.0


def test_a_band_on_the_first_or_last_row_is_clipped():
    press = np.zeros((64, 64), np.float32)
    press[0:6] = 0.3
    assert imprint.band(press).clipped
    press[:] = 0
    press[58:64] = 0.3
    assert imprint.band(press).clipped
    press[:] = 0
    press[1:63] = 0.3
    assert not imprint.band(press).clipped


def test_carries_are_split_by_where_they_ended_and_read_against_the_midpoint():
    def carry(kind, rows, place, clipped=0):
        bands = [imprint.Band(rows, rows, 30.0, False)] * (3 - clipped)
        bands += [imprint.Band(2, 2, 0.5, True)] * clipped
        return imprint.Carry(kind, bands, place, held_at=40.0)

    found = imprint.Imprints(
        carries=[
            carry("thin", 8, "target"),
            carry("thin", 8, "target", clipped=1),
            carry("thick", 10, "target"),
            carry("thick", 8, "other_target", clipped=2),  # its whole band as narrow as a thin
            carry("thick", 9, "other_target", clipped=3),  # never whole on the gel
        ],
        places=["target", "target", "target", "other_target", "other_target"],
    )
    summary = found.summary()
    assert summary["thin"]["clipped"] == 1 / 6 and summary["thick"]["frames"] == 9
    right, wrong = summary["by_place"]["target"], summary["by_place"]["other_target"]
    # Whole bands: thin 8 rows wide, thick 10, 10, 10 and 8: a midpoint of (8 + 10) / 2.
    assert right["thin"] == {
        "carries": 2,
        "clipped": 1 / 6,
        "whole": 2,
        "width": 8.0,
        "width_says_other": 0.0,
    }
    assert right["thick"]["width_says_other"] == 0.0
    assert wrong["thick"] == {
        "carries": 2,
        "clipped": (2 / 3 + 1) / 2,
        "whole": 1,
        "width": 8.0,
        "width_says_other": 1.0,
    }
    assert wrong["thin"] == {
        "carries": 0,
        "clipped": None,
        "whole": 0,
        "width": None,
        "width_says_other": None,
    }
    assert summary["wrong_bin"]["successes"] == 2
    # Thick whole widths 10 and 8 against thin 8 and 8: one win, one tie each.
    assert summary["width_auc"] == 0.75
    # Held first on row 40; carried on row 30 (0.5 where the whole carry is clipped).
    assert summary["thin"]["drift"] == {"median": -10.0, "p5": -10.0, "p95": -10.0}
    assert summary["thin"]["travel"]["median"] == (0 + 29.5) / 2  # a clipped last frame
    assert summary["thick"]["drift"]["p5"] < -10 < summary["thick"]["drift"]["median"] + 1


@pytest.mark.slow
def test_under_dart_noise_the_expert_carries_its_wires_elsewhere_on_the_gel():
    clean = imprint.expert_imprints(range(50_000, 50_002), image_size=64).summary()
    noisy = imprint.expert_imprints(range(50_000, 50_002), image_size=64, noise=0.05)
    again = imprint.expert_imprints(range(50_000, 50_002), image_size=64, noise=0.05)
    assert noisy.summary() == again.summary()  # the noise is seeded by the layout
    centres = [b.centre for kind in ("thin", "thick") for b in noisy.bands(kind)]
    assert clean["thin"]["centre"]["p5"] == clean["thin"]["centre"]["p95"]  # one height
    assert np.ptp(centres) > 5  # the noisy grasps move the band
