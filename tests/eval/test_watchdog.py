"""The sensor watchdog flags black, saturated and frozen streams and leaves healthy ones alone."""

import numpy as np
import pytest
import torch

from selvla.core.constants import VIEWS, image_key, image_mask_key
from selvla.core.errors import InvalidValueError
from selvla.eval.watchdog import (
    BLACK,
    FROZEN,
    SATURATED,
    SensorWatchdog,
    WatchdogConfig,
    parse_frozen_after,
)


def noisy(seed, size=32, level=120):
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal(level, 20, (size, size, 3)), 0, 255).astype(np.uint8)


def test_healthy_frames_of_every_sim_view_are_never_flagged():
    from selvla.sim import make_env

    watchdog = SensorWatchdog(VIEWS)
    env = make_env("valve_operation", image_size=32)
    obs, _ = env.reset(seed=100_000)
    flagged = []
    for _ in range(40):  # every frame, stricter than the rollout's one query per chunk
        for view, frame in obs["pixels"].items():
            if (reason := watchdog.check("env", view, frame)) is not None:
                flagged.append((view, reason))
        obs, *_ = env.step(env.unwrapped.expert_action())
    env.close()
    assert flagged == []


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (np.zeros((32, 32, 3), np.uint8), BLACK),
        (np.random.default_rng(0).integers(0, 9, (32, 32, 3)).astype(np.uint8), BLACK),
        (np.full((32, 32, 3), 255, np.uint8), SATURATED),
        (np.random.default_rng(0).integers(248, 256, (32, 32, 3)).astype(np.uint8), SATURATED),
    ],
)
def test_black_and_saturated_frames_are_flagged_at_once(frame, reason):
    assert SensorWatchdog(("thermal",)).check(0, "thermal", frame) == reason


def test_a_dark_but_real_scene_is_not_black():
    frame = noisy(0, level=30)  # a cold thermal scene: dark, but not dead
    assert SensorWatchdog(("thermal",)).check(0, "thermal", frame) is None


def test_a_repeated_frame_is_frozen_until_the_stream_moves_again():
    watchdog = SensorWatchdog(("tactile",))
    first = noisy(1)
    assert watchdog.check(0, "tactile", first) is None
    assert watchdog.check(0, "tactile", first.copy()) == FROZEN
    assert watchdog.check(0, "tactile", first.copy()) == FROZEN
    assert watchdog.check(0, "tactile", noisy(2)) is None
    # Streams are independent: the same frame in another stream is its first.
    assert watchdog.check(1, "tactile", noisy(2)) is None
    watchdog.forget(0)
    assert watchdog.check(0, "tactile", noisy(2)) is None


def test_frozen_after_counts_repeats():
    watchdog = SensorWatchdog(("tactile",), WatchdogConfig(frozen_after=2))
    frame = noisy(3)
    assert [watchdog.check(0, "tactile", frame) for _ in range(3)] == [None, None, FROZEN]


def test_apply_masks_only_the_faulty_rows_and_skips_missing_ones():
    watchdog = SensorWatchdog(("wrist", "thermal"))
    thermal = torch.from_numpy(np.stack([noisy(4), np.zeros((32, 32, 3), np.uint8), noisy(5)]))
    batch = {
        image_key("wrist"): torch.from_numpy(np.stack([noisy(6), noisy(7), noisy(8)])),
        image_key("thermal"): thermal,
        image_mask_key("thermal"): torch.tensor([True, True, False]),
    }
    flags = watchdog.apply(batch, ["a", "b", "c"])
    assert flags == [{}, {"thermal": BLACK}, {}]
    assert batch[image_mask_key("thermal")].tolist() == [True, False, False]
    assert batch[image_mask_key("wrist")].tolist() == [True, True, True]
    # Row "c" was missing, so it left no history: a healthy frame there next is not frozen.
    assert watchdog.apply({image_key("thermal"): thermal[2:]}, ["c"]) == [{}]


def test_thresholds_are_validated():
    with pytest.raises(InvalidValueError):
        WatchdogConfig(dark_level=250, bright_level=200)
    with pytest.raises(InvalidValueError):
        WatchdogConfig(frozen_after=0)


def test_a_slow_view_gets_its_own_count_of_repeats():
    # A thermal camera slower than the loop repeats frames while healthy; the wrist does not.
    config = WatchdogConfig(view_frozen_after={"thermal": 2})
    watchdog = SensorWatchdog(("wrist", "thermal"), config)
    thermal, wrist = noisy(9), noisy(10)
    assert [watchdog.check(0, "thermal", thermal) for _ in range(3)] == [None, None, FROZEN]
    assert [watchdog.check(0, "wrist", wrist) for _ in range(2)] == [None, FROZEN]
    assert config.frozen_after_for("wrist") == 1 and config.frozen_after_for("thermal") == 2


def test_parse_frozen_after():
    assert parse_frozen_after(["thermal=3", "tactile=2"], VIEWS) == {"thermal": 3, "tactile": 2}
    assert parse_frozen_after([], VIEWS) == {}


@pytest.mark.parametrize(
    ("item", "named"),
    [
        ("thermal", "expected VIEW=N"),
        ("thermal=", "expected VIEW=N"),
        ("thermal=2.5", "expected VIEW=N"),
        ("thermal=-1", "expected VIEW=N"),
        ("thermo=3", "reads only"),
        ("thermal=0", "thermal frozen_after=0"),
    ],
)
def test_a_bad_frozen_after_names_the_value(item, named):
    with pytest.raises(InvalidValueError, match=named):
        parse_frozen_after([item], VIEWS)


def test_a_view_named_twice_is_refused():
    with pytest.raises(InvalidValueError, match="named twice"):
        parse_frozen_after(["thermal=2", "thermal=3"], VIEWS)


def test_per_view_counts_are_validated():
    with pytest.raises(InvalidValueError, match="tactile frozen_after=0"):
        WatchdogConfig(view_frozen_after={"tactile": 0})
