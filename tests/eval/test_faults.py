"""Sensor faults: the spec, what each kind does to the frames, and rollouts that survive them."""

import numpy as np
import pytest
import torch
from eval_fakes import SPEC, FakeEnv

from selvla.core.constants import FPS, image_key, image_mask_key
from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.eval.faults import (
    ENV_OBS_SENSOR_PRESENT,
    RANDOM_ONSET_S,
    SLOW_RATE_HZ,
    FaultyEnv,
    SensorFault,
    parse_fault,
)
from selvla.eval.rollout import RolloutConfig, rollout_task


class NoisyFakeEnv(FakeEnv):
    """FakeEnv whose frames carry sensor noise, as every real sensor's do."""

    def _obs(self):
        obs = super()._obs()
        rng = np.random.default_rng([self.shade, self.t])
        for view, frame in obs["pixels"].items():
            noise = rng.integers(-3, 4, frame.shape)
            obs["pixels"][view] = np.clip(frame.astype(int) + noise, 0, 255).astype(np.uint8)
        return obs


def test_parse_fault():
    assert parse_fault("thermal:frozen@2.5") == SensorFault("thermal", "frozen", 2.5)
    assert parse_fault("tactile:dropped") == SensorFault("tactile", "dropped", None)
    assert str(parse_fault("external:noise@0")) == "external:noise@0"
    with pytest.raises(UnknownNameError, match="did you mean 'blackout'"):
        parse_fault("thermal:blackot")
    with pytest.raises(UnknownNameError, match="did you mean 'thermal'"):
        parse_fault("thermall:dropped")
    for bad in ("thermal", "thermal:frozen@", "thermal:frozen@soon", "thermal:frozen@-1"):
        with pytest.raises(InvalidValueError):
            parse_fault(bad)


def run_env(fault, steps=6):
    env = FaultyEnv(NoisyFakeEnv("fake", length=20), (fault,))
    obs, _ = env.reset(seed=3)
    frames, present = [obs["pixels"]["thermal"]], [obs[ENV_OBS_SENSOR_PRESENT]["thermal"]]
    clean = NoisyFakeEnv("fake", length=20)
    clean_obs, _ = clean.reset(seed=3)
    truth = [clean_obs["pixels"]["thermal"]]
    for _ in range(steps):
        obs, *_ = env.step(np.zeros(7, np.float32))
        clean_obs, *_ = clean.step(np.zeros(7, np.float32))
        frames.append(obs["pixels"]["thermal"])
        present.append(obs[ENV_OBS_SENSOR_PRESENT]["thermal"])
        truth.append(clean_obs["pixels"]["thermal"])
    return frames, present, truth


ONSET = 3 / FPS  # from the fourth frame (step 3) on


@pytest.mark.parametrize("kind", ["dropped", "blackout", "frozen", "noise"])
def test_each_kind_changes_the_frames_from_its_onset(kind):
    frames, present, truth = run_env(SensorFault("thermal", kind, ONSET))
    for t in range(3):  # before the onset: the real frames, present
        np.testing.assert_array_equal(frames[t], truth[t])
        assert present[t] == 1
    after = frames[3:]
    assert all(f.dtype == np.uint8 and f.shape == truth[0].shape for f in after)
    if kind in ("dropped", "blackout"):
        assert all(not f.any() for f in after)
        assert present[3:] == [0 if kind == "dropped" else 1] * len(after)
    elif kind == "frozen":
        assert all(np.array_equal(f, truth[2]) for f in after)  # the last frame before onset
    else:
        assert all(np.abs(f.astype(int) - g.astype(int)).mean() > 20
                   for f, g in zip(after, truth[3:], strict=True))  # fmt: skip


def test_a_slow_sensor_repeats_frames_between_its_own():
    steps = FPS  # one second
    frames, present, truth = run_env(SensorFault("thermal", "slow", 0.0), steps=steps - 1)
    new = [t for t in range(steps) if t == 0 or not np.array_equal(frames[t], frames[t - 1])]
    assert len(new) == SLOW_RATE_HZ and present == [1] * steps
    assert all(np.array_equal(frames[t], truth[t]) for t in new)  # each frame when it is taken
    assert np.diff(new).max() <= 2  # never two repeats in a row


def test_a_random_onset_comes_from_the_episode_seed():
    def onset(seed):
        env = FaultyEnv(NoisyFakeEnv("fake"), (SensorFault("thermal", "dropped"),))
        env.reset(seed=seed)
        return env._onsets[0]

    assert onset(5) == onset(5)
    assert onset(5) != onset(6)
    assert all(0 <= onset(s) < RANDOM_ONSET_S for s in range(20))


def test_a_fault_on_a_view_the_policy_does_not_read_is_refused():
    with pytest.raises(InvalidValueError, match="reads only"):
        RolloutConfig(views=("wrist", "thermal"), faults=("tactile:dropped",))


class MaskSpy:
    """Records the thermal mask and pixels of every query."""

    def __init__(self):
        self.masks, self.pixels = [], []

    def reset(self):
        pass

    def predict_action_chunk(self, obs):
        self.masks.append(obs[image_mask_key("thermal")].tolist())
        self.pixels.append(obs[image_key("thermal")].clone())
        return torch.zeros(len(obs[image_mask_key("thermal")]), 4, 7), None


def rollout(spy, faults, watchdog, trials=2, num_envs=1, frozen_after=(), execute_steps=2):
    config = RolloutConfig(
        trials=trials, num_envs=num_envs, execute_steps=execute_steps, image_size=16,
        views=("wrist", "thermal"), record_trials=0, timeline_trials=0,
        faults=faults, watchdog=watchdog, frozen_after=frozen_after,
    )  # fmt: skip
    results, _ = rollout_task(
        spy, "fake", config, make_env=NoisyFakeEnv, max_steps=50, prompt=SPEC.prompt,
        progress=False,
    )  # fmt: skip
    return results


def test_a_dropped_sensor_reaches_the_policy_as_missing():
    spy = MaskSpy()
    results = rollout(spy, ("thermal:dropped@0",), watchdog=False)
    assert len(results) == 2 and spy.masks and all(m == [False] for m in spy.masks)


@pytest.mark.parametrize("kind", ["blackout", "frozen", "noise", "dropped"])
def test_no_fault_crashes_a_rollout_and_the_watchdog_masks_black_and_frozen(kind):
    spy = MaskSpy()
    results = rollout(spy, (f"thermal:{kind}@0",), watchdog=True)
    assert [r.steps for r in results] == [6, 6]
    flagged = [r.watchdog_flags.get("thermal", 0) for r in results]
    queries = 3  # 6 steps, 2 executed per chunk
    if kind == "blackout":
        assert flagged == [queries, queries]
    elif kind == "frozen":  # the first frame is the frozen one: flagged from the second query
        assert flagged == [queries - 1, queries - 1]
    else:  # noise goes undetected; a dropped sensor is already missing
        assert flagged == [0, 0]
    masks = [m[0] for m in spy.masks]  # trials one after the other, 3 queries each
    if kind in ("blackout", "dropped"):
        assert masks == [False] * 6
    elif kind == "frozen":
        assert masks == [True, False, False] * 2
    else:
        assert masks == [True] * 6


def test_a_view_with_its_own_count_is_masked_later():
    spy = MaskSpy()
    results = rollout(spy, ("thermal:frozen@0",), watchdog=True, frozen_after=("thermal=2",))
    # One query in two steps: the frozen frame repeats once by the second query, twice by
    # the third, which is the first the count of 2 masks.
    assert [r.watchdog_flags.get("thermal", 0) for r in results] == [1, 1]
    assert [m[0] for m in spy.masks] == [True, True, False] * 2


def test_a_slow_sensor_keeps_its_view_with_a_count_of_two():
    # A query every step: the 9 Hz frames of steps 0..5 are numbered 0 0 1 1 2 3, so the
    # default count masks the two repeats and a count of 2 masks none.
    masked = rollout(MaskSpy(), ("thermal:slow@0",), watchdog=True, execute_steps=1)
    kept = rollout(MaskSpy(), ("thermal:slow@0",), watchdog=True, execute_steps=1,
                   frozen_after=("thermal=2",))  # fmt: skip
    assert [r.watchdog_flags.get("thermal", 0) for r in masked] == [2, 2]
    assert [r.watchdog_flags.get("thermal", 0) for r in kept] == [0, 0]


def test_frozen_after_needs_the_watchdog_and_a_view_the_policy_reads():
    with pytest.raises(InvalidValueError, match="turn on watchdog"):
        RolloutConfig(views=("wrist", "thermal"), frozen_after=("thermal=2",))
    with pytest.raises(InvalidValueError, match="reads only"):
        RolloutConfig(views=("wrist", "thermal"), watchdog=True, frozen_after=("tactile=2",))


def test_without_faults_the_watchdog_changes_nothing():
    spy, plain = MaskSpy(), MaskSpy()
    watched = rollout(spy, (), watchdog=True)
    unwatched = rollout(plain, (), watchdog=False)
    assert all(m == [True] for m in spy.masks)
    assert [r.subtask_success for r in watched] == [r.subtask_success for r in unwatched]
    assert all(r.watchdog_flags == {} for r in watched)
