"""The closed loop hands a `previous_action` policy the action its env executed last, and the
state after a reset, the same meaning the loader gives it in training."""

import functools

import gymnasium as gym
import numpy as np
import torch
from eval_fakes import SPEC, FakeEnv

from selvla.core.constants import OBS_PREVIOUS_ACTION, OBS_STATE
from selvla.eval import rollout
from selvla.eval.rollout import RolloutConfig, rollout_task


class CountingPolicy:
    """Plans chunks whose every action is the query count, and records what it was given."""

    def __init__(self):
        self.queries: list[tuple[np.ndarray, np.ndarray]] = []  # (state, previous action)

    def reset(self):
        pass

    def predict_action_chunk(self, obs):
        assert obs[OBS_PREVIOUS_ACTION].dtype == torch.float32
        for state, previous in zip(obs[OBS_STATE], obs[OBS_PREVIOUS_ACTION], strict=True):
            self.queries.append((state.numpy().copy(), previous.numpy().copy()))
        value = float(len(self.queries))
        return torch.full((len(obs[OBS_STATE]), 4, 7), value), None


def _sync(task, config, num_envs, make_env):
    factory = functools.partial(make_env, task, image_size=config.image_size, views=config.views)
    return gym.vector.SyncVectorEnv(
        [factory] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )


def test_each_query_carries_the_last_executed_action(monkeypatch):
    monkeypatch.setattr(rollout, "make_vector_env", _sync)
    policy = CountingPolicy()
    config = RolloutConfig(trials=2, image_size=16, views=("wrist",), execute_steps=2,
                           temporal_ensemble=None, record_trials=0)  # fmt: skip
    rollout_task(policy, "fake", config, make_env=FakeEnv, max_steps=50, prompt=SPEC.prompt,
                 progress=False)  # fmt: skip
    # FakeEnv episodes last 6 steps: 3 queries per trial, chunks of the query count.
    previous = [p[0] for _, p in policy.queries]
    assert previous == [0.0, 1.0, 2.0, 0.0, 4.0, 5.0]
    first_of_trial = [policy.queries[0], policy.queries[3]]
    for state, previous_action in first_of_trial:  # after a reset: the state itself
        assert np.array_equal(state, previous_action)
