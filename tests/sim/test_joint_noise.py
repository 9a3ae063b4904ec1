"""`JointNoise` perturbs only the joints, within their ranges, reproducibly, and holds a draw."""

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.sim import robot
from selvla.sim.joint_noise import JointNoise

SCALE = np.array([0.7, 0.2, 0.2, 0.01, 0.3, 0.7])
CLEAN = np.array([0.0, -0.5, 0.8, 0.0, 0.4, 0.1, 1.0])


def _offsets(noise, calls):
    return [noise(CLEAN)[:6] - CLEAN[:6] for _ in range(calls)]


def test_the_same_seed_gives_the_same_noise_and_the_gripper_is_untouched():
    first = JointNoise(0.05, SCALE, np.random.default_rng(3))
    second = JointNoise(0.05, SCALE, np.random.default_rng(3))
    a, b = first(CLEAN), second(CLEAN)
    assert np.array_equal(a, b) and a[6] == CLEAN[6]
    assert not np.allclose(a[:6], CLEAN[:6])


def test_noise_is_in_normalised_units_per_joint():
    offsets = np.stack(_offsets(JointNoise(0.05, SCALE, np.random.default_rng(0)), 4000))
    assert np.allclose(offsets.std(0), 0.05 * SCALE, rtol=0.08)


def test_a_held_draw_changes_only_at_hold_boundaries():
    offsets = _offsets(JointNoise(0.1, SCALE, np.random.default_rng(1), hold=3), 7)
    assert np.array_equal(offsets[0], offsets[2]) and np.array_equal(offsets[3], offsets[5])
    assert not np.allclose(offsets[2], offsets[3]) and not np.allclose(offsets[5], offsets[6])


def test_perturbed_targets_stay_within_the_joint_ranges():
    noise = JointNoise(0.9, SCALE * 50, np.random.default_rng(2))
    for _ in range(50):
        q = noise(CLEAN)[:6]
        assert np.all(q >= robot.ARM_RANGES[:, 0]) and np.all(q <= robot.ARM_RANGES[:, 1])


@pytest.mark.parametrize("kwargs", [{"sigma": -0.1}, {"sigma": float("nan")}, {"hold": 0}])
def test_bad_noise_settings_are_refused(kwargs):
    settings = {"sigma": 0.05, "hold": 1, **kwargs}
    with pytest.raises(InvalidValueError):
        JointNoise(settings["sigma"], SCALE, np.random.default_rng(0), hold=settings["hold"])
