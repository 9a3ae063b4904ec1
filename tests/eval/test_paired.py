"""The paired comparison of two policies on the same evaluation seeds."""

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.eval.paired import paired_difference


def test_mean_is_the_per_trial_difference_and_the_interval_brackets_it():
    rng = np.random.default_rng(1)
    theirs = {f"t/{i}": float(rng.integers(0, 2)) for i in range(200)}
    ours = {k: min(1.0, v + float(rng.random() < 0.2)) for k, v in theirs.items()}
    got = paired_difference(ours, theirs)
    expected = np.mean([ours[k] - theirs[k] for k in ours])
    assert got["mean"] == pytest.approx(expected) and got["trials"] == 200
    low, high = got["ci95"]
    assert low < expected < high
    assert low > 0  # a 0.2 · P(theirs = 0) ≈ 0.1 gain over 200 trials is clearly above 0
    # the same scores give exactly zero, however they vary across trials
    assert paired_difference(theirs, theirs) == {"mean": 0.0, "ci95": [0.0, 0.0], "trials": 200}


def test_pairing_requires_the_same_trials():
    with pytest.raises(InvalidValueError, match=r"not in both: \['t/2'\]"):
        paired_difference({"t/1": 1.0, "t/2": 0.0}, {"t/1": 0.0})
    with pytest.raises(InvalidValueError, match="at least one"):
        paired_difference({}, {})
