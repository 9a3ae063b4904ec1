"""The closed loop hands a privileged policy the privileged signal of its own env, read from the
env's info at reset and after each step (it may change within an episode); without it in the
info the key is absent and a privileged policy says so."""

import functools

import gymnasium as gym
import numpy as np
import pytest
import torch
from eval_fakes import SPEC, FakeEnv

from selvla.core.constants import INFO_PRIVILEGED_SIGNAL, OBS_PRIVILEGED, image_key
from selvla.core.errors import InvalidValueError
from selvla.eval import rollout
from selvla.eval.rollout import RolloutConfig, obs_to_batch, rollout_task
from selvla.model import Policy, policy_config
from selvla.model.profiling import synthetic_normalizer

RGB = ("wrist", "external")


class HiddenEnv(FakeEnv):
    """FakeEnv whose info reports a hidden variable, the parity of its layout's shade (so the
    policy can tell from the image which value its row must carry)."""

    def _info(self):
        return {**super()._info(), INFO_PRIVILEGED_SIGNAL: int(self.shade % 2)}


class TurningEnv(FakeEnv):
    """FakeEnv whose signal turns from 0 to 1 after its second step, as the battery nearest the
    tool does when the arm moves on to the other one."""

    def _info(self):
        return {**super()._info(), INFO_PRIVILEGED_SIGNAL: int(self.t >= 2)}


class RecordingPolicy:
    def __init__(self):
        self.rows: list[tuple[int, float]] = []  # (shade, privileged) of every queried row

    def reset(self):
        pass

    def predict_action_chunk(self, obs):
        shades = obs[image_key("wrist")][:, 0, 0, 0].tolist()
        assert obs[OBS_PRIVILEGED].shape == (len(shades), 1)
        assert obs[OBS_PRIVILEGED].dtype == torch.float32
        self.rows += zip(shades, obs[OBS_PRIVILEGED][:, 0].tolist(), strict=True)
        return torch.zeros(len(shades), 4, 7), None


def _sync(task, config, num_envs, make_env):
    factory = functools.partial(make_env, task, image_size=config.image_size, views=config.views)
    return gym.vector.SyncVectorEnv(
        [factory] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )


def _run(policy, make_env, trials, num_envs=1, image_size=16, views=("wrist", "thermal")):
    config = RolloutConfig(
        trials=trials, num_envs=num_envs, image_size=image_size, views=views, execute_steps=2,
        record_trials=0,
    )  # fmt: skip
    return rollout_task(
        policy, "fake", config, make_env=make_env, max_steps=50, prompt=SPEC.prompt,
        progress=False,
    )  # fmt: skip


def test_obs_to_batch_adds_the_hidden_variable_of_each_row():
    obs = {
        "pixels": {"wrist": np.zeros((3, 4, 4, 3), np.uint8)},
        "agent_pos": np.zeros((3, 7), np.float32),
    }
    prompts = ["p"] * 3
    assert OBS_PRIVILEGED not in obs_to_batch(obs, [0, 2], prompts, ("wrist",))
    hidden = np.array([1.0, np.nan, 0.0], np.float32)
    batch = obs_to_batch(obs, [2, 0], prompts, ("wrist",), hidden)
    assert batch[OBS_PRIVILEGED].dtype == torch.float32
    assert batch[OBS_PRIVILEGED].tolist() == [[0.0], [1.0]]
    # A row whose env never reported it: left out, so a privileged policy names the key.
    assert OBS_PRIVILEGED not in obs_to_batch(obs, [0, 1], prompts, ("wrist",), hidden)


def test_every_query_carries_its_own_envs_hidden_variable(monkeypatch):
    # Two in-process envs, five trials: slots are reset with new layouts as episodes end.
    monkeypatch.setattr(rollout, "make_vector_env", _sync)
    policy = RecordingPolicy()
    results, _ = _run(policy, HiddenEnv, trials=5, num_envs=2)
    assert len(results) == 5
    shades = {shade for shade, _ in policy.rows}
    assert len(shades) > 1 and {value for _, value in policy.rows} == {0.0, 1.0}
    assert all(value == shade % 2 for shade, value in policy.rows)


def test_a_query_carries_the_signal_of_its_step_not_of_the_reset():
    policy = RecordingPolicy()
    (result,), _ = _run(policy, TurningEnv, trials=1)  # queries at steps 0, 2, 4 (2 executed each)
    assert result.steps == 6
    assert [value for _, value in policy.rows] == [0.0, 1.0, 1.0]


def test_a_privileged_policy_runs_in_the_closed_loop():
    torch.manual_seed(0)
    config = policy_config("privileged", size="tiny", horizon=4)
    policy = Policy(config, synthetic_normalizer()).eval()
    results, _ = _run(policy, HiddenEnv, trials=2, image_size=32, views=RGB)
    assert [r.steps for r in results] == [6, 6]
    with pytest.raises(InvalidValueError, match=r"lacks 'observation\.privileged'"):
        _run(policy, FakeEnv, trials=1, image_size=32, views=RGB)


def _offline_dataset(root, hidden):
    from selvla.data import Dataset
    from synthetic import make_episodes, write_dataset

    episodes = make_episodes([6, 5], size=32, pixels="noise", scale=0.1)
    for episode, value in zip(episodes, hidden or [], strict=False):
        episode.privileged = np.full((len(episode), 1), value, np.float32)
    return Dataset(write_dataset(root, episodes), RGB, horizon=4)


def test_the_open_loop_probe_reads_it_from_the_dataset(tmp_path):
    from selvla.eval.offline import action_error_by_phase

    torch.manual_seed(0)
    policy = Policy(policy_config("privileged", size="tiny", horizon=4), synthetic_normalizer())
    dataset = _offline_dataset(tmp_path / "a", [0.0, 1.0])
    result = action_error_by_phase(policy.eval(), dataset, stride=1)
    assert result["frames"] == 11 and 0 < result["error"] < float("inf")
    with pytest.raises(InvalidValueError, match=r"no 'observation\.privileged' feature"):
        action_error_by_phase(policy, _offline_dataset(tmp_path / "b", None))
