"""DAgger rollouts: the policy's actions are executed, the recovering expert's are recorded, and
a collection keeps the rollouts that failed."""

import numpy as np
import pytest
import torch

from selvla.core.constants import OBS_PREVIOUS_ACTION, OBS_PRIVILEGED, OBS_STATE
from selvla.core.errors import InvalidValueError
from selvla.data.collect import CollectPlan, collect
from selvla.data.reader import DatasetReader
from selvla.data.writer import WriterConfig
from selvla.eval.dagger import DAGGER_FIRST_SEED, GRIPPER_LABELS, DaggerExpert
from selvla.sim.ik import ArmIK
from selvla.sim.recovering_expert import LAG_M

HORIZON = 16


class StillPolicy:
    """Holds the arm where it is (every action of a chunk is the observed state), gripper open."""

    def __init__(self):
        self.batches, self.resets = [], 0

    def reset(self):
        self.resets += 1

    def predict_action_chunk(self, obs):
        self.batches.append(obs)
        state = obs[OBS_STATE].clone()
        state[:, 6] = 0.0
        return state[:, None, :].repeat(1, HORIZON, 1), None


@pytest.fixture(scope="module")
def rollout():
    policy = StillPolicy()
    expert = DaggerExpert(policy, execute_steps=8, temporal_ensemble=None)  # receding horizon
    try:
        episode = expert("battery_sorting", DAGGER_FIRST_SEED, image_size=16, views=("wrist",))
    finally:
        expert.close()
    return policy, episode


def test_the_policy_acts_and_the_expert_labels(rollout):
    _, episode = rollout
    # The arm stayed where the policy held it ...
    assert np.abs(episode.state[:, :6] - episode.state[0, :6]).max() < 0.02
    # ... while every label says where the recovering expert would go from there: towards the
    # first battery, and no farther ahead of the still tool than the plan's wait allows (a plan
    # that did not wait ran 58 mm ahead before it snapped back to the tool).
    ik = ArmIK()
    ahead = [
        np.linalg.norm(ik.tcp_position(label) - ik.tcp_position(state))
        for label, state in zip(episode.action[:, :6], episode.state[:, :6], strict=True)
    ]
    assert 0.02 < max(ahead) < LAG_M + 0.01
    assert not all(episode.success.values())
    assert len(episode) == 300  # the task's cap: holding still never ends it
    assert episode.images["wrist"].shape == (300, 16, 16, 3)


def test_the_policy_is_queried_every_executed_chunk_with_what_a_closed_loop_knows(rollout):
    policy, episode = rollout
    assert policy.resets == 1
    assert len(policy.batches) == len(episode) // 8 + (len(episode) % 8 > 0)
    first, later = policy.batches[0], policy.batches[1]
    assert torch.equal(first[OBS_PREVIOUS_ACTION], first[OBS_STATE])  # after the reset
    assert first[OBS_PRIVILEGED].shape == (1, 1)
    assert later[OBS_PREVIOUS_ACTION][0, 6] == 0.0  # the action executed last


class ClosedStillPolicy(StillPolicy):
    """StillPolicy with the gripper closed."""

    def predict_action_chunk(self, obs):
        chunk, _ = super().predict_action_chunk(obs)
        chunk[..., 6] = 1.0
        return chunk, None


def test_with_executed_gripper_labels_the_expert_labels_the_arm_only():
    labels = {}
    for source in GRIPPER_LABELS:
        expert = DaggerExpert(ClosedStillPolicy(), max_steps=20, gripper_label=source)
        try:
            labels[source] = expert("battery_sorting", DAGGER_FIRST_SEED, views=("wrist",))
        finally:
            expert.close()
    assert (labels["expert"].action[:, 6] == 0.0).all()  # approaching: "open"
    assert (labels["executed"].action[:, 6] == 1.0).all()  # what the policy did
    np.testing.assert_array_equal(labels["executed"].action[:, :6], labels["expert"].action[:, :6])
    with pytest.raises(ValueError, match="executed"):
        DaggerExpert(StillPolicy(), gripper_label="policy")


def test_by_default_the_policy_is_queried_every_step_as_the_evaluator_does():
    policy = StillPolicy()
    expert = DaggerExpert(policy, max_steps=12)
    assert (expert.execute_steps, expert.temporal_ensemble) == (1, 0.01)
    try:
        episode = expert("battery_sorting", DAGGER_FIRST_SEED, image_size=16, views=("wrist",))
    finally:
        expert.close()
    assert len(episode) == 12 and len(policy.batches) == 12


def test_dagger_rollouts_take_no_action_noise():
    with pytest.raises(InvalidValueError, match="no action noise or early close"):
        DaggerExpert(StillPolicy())("battery_sorting", 0, action_noise=0.05)


def test_a_collection_that_keeps_failures_writes_the_failed_rollouts(tmp_path, rollout):
    _, episode = rollout
    failed = []

    def expert(
        task, seed, image_size=64, views=(), action_noise=0.0, early_close=0.0, grasp_settle=0
    ):
        failed.append(seed)
        return episode

    config = WriterConfig(image_size=(16, 16), views=("wrist",))
    plan = CollectPlan(("battery_sorting",), 2, DAGGER_FIRST_SEED, keep_failed=True)
    report = collect(tmp_path / "kept", plan, expert, config, progress=False)
    assert report.episodes == 2 and failed == [DAGGER_FIRST_SEED, DAGGER_FIRST_SEED + 1]
    assert len(DatasetReader(tmp_path / "kept", cache_dir=None).episodes) == 2
    strict = CollectPlan(("battery_sorting",), 1, max_failures=2)
    with pytest.raises(Exception, match="failed 2 seeds in a row"):
        collect(tmp_path / "skipped", strict, expert, config, progress=False)
