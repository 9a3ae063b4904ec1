import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.labeling.metrics import compare_labels, order_violations
from selvla.labeling.perturb import episode_rng, perturb_labels


def _labels(*runs):
    """Labels from (length, [e, t, c]) runs."""
    return np.concatenate([np.tile(np.float32(v), (n, 1)) for n, v in runs])


REF = _labels((30, [1, 0, 0]), (30, [0, 1, 0]), (30, [0, 0, 1]))


def test_identical_sources_are_perfect():
    result = compare_labels({0: REF}, {0: REF.copy()})
    assert result["frame_accuracy"] == 1.0 and result["order_violations"] == 0
    assert all(m["f1"] == 1.0 for m in result["cameras"].values())
    assert result["boundary_error_s"]["mean"] == 0.0
    assert result["boundary_error_s"]["matched"] == 4  # thermal on/off, external off, tactile on


def test_shifted_boundary_error_in_seconds():
    hyp = _labels((45, [1, 0, 0]), (15, [0, 1, 0]), (30, [0, 0, 1]))
    result = compare_labels({0: REF}, {0: hyp}, fps=15)
    assert result["frame_accuracy"] == pytest.approx(75 / 90)
    thermal = result["cameras"]["thermal"]
    assert thermal["precision"] == 1.0 and thermal["recall"] == pytest.approx(0.5)
    assert result["boundary_error_s"]["max"] == pytest.approx(1.0)  # 15 frames at 15 Hz
    assert result["order_violations"] == 0


def test_order_violations_count_going_back():
    back = _labels((30, [1, 0, 0]), (30, [0, 1, 0]), (10, [1, 0, 0]), (20, [0, 0, 1]))
    assert order_violations(REF, back) == 1
    assert order_violations(REF, REF) == 0


def test_missing_episode_or_shape_is_named():
    with pytest.raises(InvalidValueError, match="lacks episodes \\[1\\]"):
        compare_labels({0: REF, 1: REF}, {0: REF})
    with pytest.raises(InvalidValueError, match="must both be"):
        compare_labels({0: REF}, {0: REF[:10]})


def test_perturb_is_seeded_and_controlled():
    same = perturb_labels(REF, 0.1, 5, episode_rng(3, 7))
    assert np.array_equal(same, perturb_labels(REF, 0.1, 5, episode_rng(3, 7)))
    assert not np.array_equal(same, perturb_labels(REF, 0.1, 5, episode_rng(4, 7)))
    assert np.array_equal(perturb_labels(REF, 0.0, 0, episode_rng(0, 0)), REF)
    flipped = perturb_labels(REF, 0.2, 0, episode_rng(0, 0))
    assert 0.15 < np.mean(flipped != REF) < 0.25
    assert np.array_equal(perturb_labels(REF, 1.0, 0, episode_rng(0, 0)), 1 - REF)


def test_shift_moves_boundaries_only_within_range():
    for seed in range(20):
        shifted = perturb_labels(REF, 0.0, 6, episode_rng(seed, 0))
        result = compare_labels({0: REF}, {0: shifted})
        assert result["order_violations"] == 0
        assert result["boundary_error_s"]["max"] <= 6 / 15 + 1e-9
        assert shifted.dtype == np.float32 and shifted.shape == REF.shape


def test_perturb_bad_arguments():
    with pytest.raises(InvalidValueError, match="flip probability"):
        perturb_labels(REF, 1.5, 0, episode_rng(0, 0))
    with pytest.raises(InvalidValueError, match="shift"):
        perturb_labels(REF, 0.0, -1, episode_rng(0, 0))
