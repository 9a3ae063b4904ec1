import json

import numpy as np
import pytest
import torch

from selvla.core.constants import ACTION, OBS_STATE
from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.data.normalizer import (
    DEFAULT_MODES,
    GRIPPER_FLOOR,
    JOINT_FLOOR_RAD,
    SCALE_FLOORS,
    Normalizer,
    scale_report,
)


def _stats(values: np.ndarray) -> dict:
    return {
        "mean": values.mean(0).tolist(),
        "std": values.std(0).tolist(),
        "min": values.min(0).tolist(),
        "max": values.max(0).tolist(),
        "q01": np.quantile(values, 0.01, axis=0).tolist(),
        "q99": np.quantile(values, 0.99, axis=0).tolist(),
    }


@pytest.fixture
def stats():
    rng = np.random.default_rng(0)
    return {
        OBS_STATE: _stats(rng.normal(2.0, 3.0, size=(1000, 7))),
        ACTION: _stats(rng.uniform(-1.0, 5.0, size=(1000, 7))),
    }


def test_mean_std_and_quantile_maps(stats):
    norm = Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "quantile"})
    mean = torch.tensor(stats[OBS_STATE]["mean"])
    std = torch.tensor(stats[OBS_STATE]["std"])
    assert torch.allclose(norm.normalize(OBS_STATE, mean + std), torch.ones(7), atol=1e-5)
    q01, q99 = torch.tensor(stats[ACTION]["q01"]), torch.tensor(stats[ACTION]["q99"])
    assert torch.allclose(norm.normalize(ACTION, q01), -torch.ones(7), atol=1e-5)
    assert torch.allclose(norm.normalize(ACTION, q99), torch.ones(7), atol=1e-5)


def test_unnormalize_inverts_normalize_on_batched_chunks(stats):
    norm = Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "min_max"})
    x = torch.randn(4, 16, 7)
    assert torch.allclose(norm.unnormalize(ACTION, norm.normalize(ACTION, x)), x, atol=1e-5)


def test_config_and_state_dict_rebuild_the_same_normaliser(stats):
    norm = Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "quantile"})
    rebuilt = Normalizer.from_config(norm.config())
    rebuilt.load_state_dict(norm.state_dict())
    x = torch.randn(3, 7)
    assert torch.equal(rebuilt.normalize(ACTION, x), norm.normalize(ACTION, x))


def test_constant_feature_does_not_divide_by_zero():
    stats = {ACTION: {"q01": [1.0, 2.0], "q99": [1.0, 2.0]}}
    norm = Normalizer.from_stats(stats, {ACTION: "quantile"})
    assert torch.isfinite(norm.normalize(ACTION, torch.tensor([1.0, 3.0]))).all()


def test_bad_mode_missing_stat_and_unknown_key_are_named(stats):
    with pytest.raises(UnknownNameError, match="did you mean 'quantile'"):
        Normalizer.from_stats(stats, {ACTION: "quantil"})
    with pytest.raises(InvalidValueError, match="lack \\['q01', 'q99'\\]"):
        Normalizer.from_stats({ACTION: {"mean": [0.0]}}, {ACTION: "quantile"})
    norm = Normalizer.from_stats(stats, {ACTION: "quantile"})
    with pytest.raises(UnknownNameError, match=r"normalised feature 'observation\.state'"):
        norm.normalize(OBS_STATE, torch.zeros(7))


# ---- scale floors ---------------------------------------------------------------------------


@pytest.fixture
def robot_stats():
    """Demonstration-like stats: joint 4 (index 3) barely moves, as IK round-off; the rest move
    by tenths of a radian and the gripper opens and closes fully."""
    rng = np.random.default_rng(1)
    values = rng.normal(0.0, 0.3, size=(2000, 7))
    values[:, 3] = 1e-3 * rng.normal(size=2000)
    values[:, 6] = rng.integers(0, 2, size=2000)
    actions = values.copy()
    actions[:, 3] = 3e-5 * rng.uniform(-1.0, 1.0, size=2000)
    return {OBS_STATE: _stats(values), ACTION: _stats(actions)}


def test_default_floors_are_the_robots_physical_resolution():
    assert SCALE_FLOORS[OBS_STATE] == SCALE_FLOORS[ACTION]
    assert SCALE_FLOORS[ACTION] == (JOINT_FLOOR_RAD,) * 6 + (GRIPPER_FLOOR,)


def test_a_joint_that_barely_moves_normalises_to_a_bounded_value(robot_stats):
    norm = Normalizer.from_stats(robot_stats, DEFAULT_MODES)
    unfloored = Normalizer.from_stats(robot_stats, DEFAULT_MODES, floors={})
    for key in (OBS_STATE, ACTION):
        loc = norm.normalize(key, torch.zeros(7))  # near the data's centre
        # Half a degree off on joint 4, a physically small deviation (~1 mm at the tool tip).
        deviation = torch.zeros(7)
        deviation[3] = 0.01
        assert abs(norm.normalize(key, deviation)[3] - loc[3]) <= 1.0 + 1e-5
        # Without floors the same deviation is tens to hundreds of units away.
        gap = unfloored.normalize(key, deviation) - unfloored.normalize(key, torch.zeros(7))
        assert abs(gap[3]) > 5.0


def test_scales_above_the_floor_are_unchanged(robot_stats):
    norm = Normalizer.from_stats(robot_stats, DEFAULT_MODES)
    unfloored = Normalizer.from_stats(robot_stats, DEFAULT_MODES, floors={})
    x = torch.randn(5, 7)
    moving = [0, 1, 2, 4, 5, 6]
    for key in (OBS_STATE, ACTION):
        assert torch.equal(
            norm.normalize(key, x)[:, moving], unfloored.normalize(key, x)[:, moving]
        )
        assert torch.allclose(norm.unnormalize(key, norm.normalize(key, x)), x, atol=1e-6)


def test_scale_report_names_the_floored_dimensions(robot_stats):
    rows = scale_report(robot_stats)
    assert [(row.feature, row.dim) for row in rows if row.floored] == [(OBS_STATE, 3), (ACTION, 3)]
    for row in rows:
        assert row.scale == max(row.data_scale, row.floor)
    state_4 = next(row for row in rows if row.feature == OBS_STATE and row.dim == 3)
    assert state_4.mode == "mean_std" and state_4.floor == JOINT_FLOOR_RAD
    assert state_4.data_scale == pytest.approx(1e-3, rel=0.1)
    # The report says what the normaliser does.
    norm = Normalizer.from_stats(robot_stats, DEFAULT_MODES)
    scales = norm.unnormalize(ACTION, torch.ones(7)) - norm.unnormalize(ACTION, torch.zeros(7))
    expected = [row.scale for row in rows if row.feature == ACTION]
    assert torch.allclose(scales, torch.tensor(expected), rtol=1e-5)


def test_save_and_load_keep_the_floors(robot_stats):
    floors = {OBS_STATE: [0.02] * 6 + [0.1], ACTION: 0.03}  # one number: every dimension
    norm = Normalizer.from_stats(robot_stats, DEFAULT_MODES, floors=floors)
    config = json.loads(json.dumps(norm.config()))  # as a checkpoint's config.json holds it
    assert config["floors"] == {OBS_STATE: floors[OBS_STATE], ACTION: [0.03] * 7}
    rebuilt = Normalizer.from_config(config)
    rebuilt.load_state_dict(norm.state_dict())
    assert rebuilt.floors == norm.floors
    assert rebuilt.config() == norm.config()
    x = torch.randn(3, 7)
    for key in (OBS_STATE, ACTION):
        assert torch.equal(rebuilt.normalize(key, x), norm.normalize(key, x))


def test_a_normaliser_saved_before_floors_loads_with_none(robot_stats):
    unfloored = Normalizer.from_stats(robot_stats, DEFAULT_MODES, floors={})
    old_config = {k: v for k, v in unfloored.config().items() if k != "floors"}
    rebuilt = Normalizer.from_config(old_config)
    rebuilt.load_state_dict(unfloored.state_dict())
    assert rebuilt.floors == {}
    x = torch.randn(3, 7)
    assert torch.equal(rebuilt.normalize(ACTION, x), unfloored.normalize(ACTION, x))


def test_floors_of_the_wrong_shape_or_sign_are_refused(robot_stats):
    with pytest.raises(InvalidValueError, match=r"floors of 'action' have shape \[6\]"):
        Normalizer.from_stats(robot_stats, DEFAULT_MODES, floors={ACTION: [0.01] * 6})
    with pytest.raises(InvalidValueError, match="finite and >= 0"):
        Normalizer.from_stats(robot_stats, DEFAULT_MODES, floors={ACTION: -0.01})
    with pytest.raises(UnknownNameError, match="feature with floors"):
        Normalizer({ACTION: "quantile"}, {ACTION: (7,)}, floors={"actoin": [0.01] * 7})


def test_default_floors_only_floor_the_robots_vector():
    """A feature of another length than the 6 joints + gripper gets no default floor (its
    dimensions mean something else); floors passed for it must match it."""
    two_dims = {ACTION: _stats(np.zeros((5, 2)))}
    norm = Normalizer.from_stats(two_dims, {ACTION: "quantile"})
    assert norm.floors == {}
    assert [row.floored for row in scale_report(two_dims, {ACTION: "quantile"})] == [True, True]
    with pytest.raises(InvalidValueError, match=r"floors of 'action' have shape \[7\]"):
        Normalizer.from_stats(two_dims, {ACTION: "quantile"}, floors=SCALE_FLOORS)
