"""The scene-overlap metric (`selvla.eval.attention`) on synthetic masks and maps with known
answers."""

import numpy as np
import pytest

from selvla.eval.attention import CONTACT, RELEVANT, PhaseOverlap, dilate, region_masks, shares


def test_shares_of_a_known_map_and_mask():
    saliency = np.zeros((10, 10))
    saliency[:5, :] = 1.0  # the top half holds all the mass, uniformly
    mask = np.zeros((10, 10), dtype=bool)
    mask[:5, :4] = True  # 20 pixels: 40 % of the mass, 20 % of the area
    mass, area = shares(saliency, mask)
    assert mass == pytest.approx(0.4)
    assert area == pytest.approx(0.2)
    assert shares(np.zeros((10, 10)), mask) == (None, pytest.approx(0.2))


def test_region_masks_contact_and_relevant():
    ids = np.full((12, 12), -1)
    ids[2:6, 2:6] = 7  # an object geom
    ids[6:10, 2:6] = 3  # a finger right below it, touching
    ids[0:2, 10:12] = 5  # a destination, far away
    groups = {"handle": np.array([7]), "gripper": np.array([3]), "destination": np.array([5])}
    masks = region_masks(ids, groups, objects=("handle",), radius=1)
    assert masks["handle"].sum() == 16 and masks["gripper"].sum() == 16
    # within 1 px of both: rows 5..6 (one row on each side of the seam), columns 1..6
    expected = np.zeros((12, 12), dtype=bool)
    expected[5:7, 1:7] = True
    np.testing.assert_array_equal(masks[CONTACT], expected)
    np.testing.assert_array_equal(masks[RELEVANT], masks["handle"] | expected)
    assert not (masks[RELEVANT] & masks["destination"]).any()


def test_dilate_grows_a_pixel_into_a_square():
    mask = np.zeros((7, 7), dtype=bool)
    mask[3, 3] = True
    assert dilate(mask, 2).sum() == 25
    assert dilate(mask, 0).sum() == 1


def test_phase_overlap_averages_per_phase():
    mask = np.zeros((4, 4), dtype=bool)
    mask[0, :] = True  # a quarter of the image
    on_mask, uniform = np.zeros((4, 4)), np.ones((4, 4))
    on_mask[0, 0] = 2.0
    overlap = PhaseOverlap()
    overlap.add("approaching", on_mask, {"valve": mask})
    overlap.add("approaching", uniform, {"valve": mask})
    overlap.add("rotating", np.zeros((4, 4)), {"valve": mask})  # no mass: not counted
    other = PhaseOverlap()
    other.add("rotating", uniform, {"valve": mask})
    overlap.extend(other)
    summary = overlap.summary(("approaching", "rotating", "pressing"))
    approaching = summary["approaching"]["valve"]
    assert approaching["mass"] == pytest.approx((1.0 + 0.25) / 2)
    assert approaching["area"] == pytest.approx(0.25)
    assert approaching["lift"] == pytest.approx(2.5)
    assert approaching["frames"] == 2
    assert summary["rotating"]["valve"]["lift"] == pytest.approx(1.0)  # uniform: lift 1
    assert summary["pressing"] == {}


def test_the_benchmark_figure_draws_every_task(tmp_path):
    from selvla.eval.explain_figure import plot_scene_overlap

    cell = {"mass": 0.3, "area": 0.1, "lift": 3.0, "frames": 4}
    overlap = {"approaching": {"valve": cell, RELEVANT: cell}, "rotating": {RELEVANT: cell}}
    runs = {
        "with labels": {"tasks": {"valve_operation": {"scene_overlap": overlap}}},
        "without": {"tasks": {"valve_operation": {"scene_overlap": overlap},
                              "wire_selection": {"scene_overlap": {}}}},
    }  # fmt: skip
    path = plot_scene_overlap(runs, tmp_path / "attention.png", title="test")
    assert path.stat().st_size > 0
