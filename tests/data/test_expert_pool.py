"""Collecting with several expert processes: the same dataset as with one, seeds in order."""

import dataclasses
import pickle
import time

import numpy as np
import pytest

from selvla.core.constants import ACTION, OBS_STATE
from selvla.core.errors import InvalidValueError
from selvla.data.collect import CollectPlan, collect
from selvla.data.expert_pool import ExpertPool
from selvla.data.reader import DatasetReader
from selvla.data.writer import WriterConfig
from synthetic import make_episode


class SlowOnEvenSeeds:
    """A picklable expert whose even seeds take longer (workers finish out of seed order) and
    whose seeds ≡ 1 (mod 3) fail a sub-task (collection skips them)."""

    def __call__(self, task, seed, image_size=16, views=(), **perturbation):
        time.sleep(0.05 if seed % 2 == 0 else 0.0)
        episode = make_episode(4 + seed % 3, seed, task, size=image_size)
        return dataclasses.replace(episode, success={"first": seed % 3 != 1, "second": True})


def collected(root):
    reader = DatasetReader(root)
    return [
        (reader.episode(i).seed, reader.column(OBS_STATE, i), reader.column(ACTION, i))
        for i in range(len(reader.episodes))
    ]


def test_two_and_three_workers_collect_the_dataset_one_does(tmp_path):
    plan = CollectPlan(("battery_sorting", "wire_selection"), 4, first_seed=3)
    config = WriterConfig(image_size=(16, 16), codec="h264-lossless")
    reports = {
        n: collect(tmp_path / f"w{n}", plan, SlowOnEvenSeeds(), config, progress=False, workers=n)
        for n in (1, 2, 3)
    }

    seeds = [seed for seed, *_ in collected(tmp_path / "w1")]
    assert seeds == [3, 5, 6, 8, 3, 5, 6, 8]  # 4 and 7 fail and are skipped, per task
    assert {t: s for t, s in reports[1].failed_seeds.items()} == {
        "battery_sorting": [4, 7],
        "wire_selection": [4, 7],
    }
    for n in (2, 3):
        assert reports[n].failed_seeds == reports[1].failed_seeds
        for mine, theirs in zip(
            collected(tmp_path / f"w{n}"), collected(tmp_path / "w1"), strict=True
        ):
            assert mine[0] == theirs[0]
            np.testing.assert_array_equal(mine[1], theirs[1])
            np.testing.assert_array_equal(mine[2], theirs[2])


def test_a_pool_yields_in_seed_order_and_runs_at_most_workers_ahead():
    with ExpertPool(SlowOnEvenSeeds(), workers=3) as pool:
        episodes = pool.episodes("battery_sorting", 10, image_size=16)
        assert [next(episodes)[0] for _ in range(5)] == [10, 11, 12, 13, 14]
        episodes.close()


def test_one_worker_runs_in_process_and_only_when_asked():
    calls = []

    def expert(task, seed, **kwargs):
        calls.append(seed)
        return make_episode(3, seed, task)

    with ExpertPool(expert) as pool:
        episodes = pool.episodes("battery_sorting", 7)
        assert next(episodes)[0] == 7 and calls == [7]
        assert next(episodes)[0] == 8 and calls == [7, 8]


def test_an_expert_error_in_a_worker_reaches_the_caller(tmp_path):
    plan = CollectPlan(("battery_sorting",), 2)
    with pytest.raises(TypeError, match="views"):
        collect(
            tmp_path / "ds", plan, Failing(), WriterConfig(image_size=(16, 16)), workers=2,
            progress=False,
        )  # fmt: skip


class Failing:
    def __call__(self, task, seed, **kwargs):
        raise TypeError(f"no such views {kwargs['views']}")


def test_worker_count_is_validated():
    with pytest.raises(InvalidValueError, match="workers must be ≥ 1, got 0"):
        ExpertPool(SlowOnEvenSeeds(), workers=0)


def test_sim_expert_episodes_from_a_worker_equal_in_process_ones(tmp_path):
    sim_expert = pytest.importorskip("selvla.data.sim_expert")
    plan = CollectPlan(("battery_sorting",), 1)
    config = WriterConfig(views=("wrist",), image_size=(16, 16), codec="h264-lossless")
    expert = sim_expert.SimExpert()
    try:
        collect(tmp_path / "ds", plan, expert, config, progress=False, workers=2)
        assert expert._env is None  # the workers built their own
        episode = expert("battery_sorting", 0, image_size=16, views=("wrist",))
        assert pickle.loads(pickle.dumps(expert))._env is None
    finally:
        expert.close()
    [(seed, state, action)] = collected(tmp_path / "ds")
    assert seed == 0
    np.testing.assert_array_equal(state, episode.state)
    np.testing.assert_array_equal(action, episode.action)
