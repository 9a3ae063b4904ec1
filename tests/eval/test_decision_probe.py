"""The decision probe: queries at the start of the stages that decide, and a policy scored by
whose expert its chunk follows."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from selvla.core.constants import OBS_PRIVILEGED
from selvla.eval.decision_probe import decision_queries, probe_policy, query_batch
from selvla.sim.decisions import START_FRAMES, Rollout

T, H = 12, 4
STAGES = np.array([0, 0, 0, 1, 1, 1, 1, 1, 1, 2, 2, 2])


def rollout(hidden: int) -> Rollout:
    """Both episodes hold still in stage 0; in stage 1 hidden 0 swings the shoulder one way, 1 the
    other; stage 1's goals differ by 300 mm (it decides), stage 2's do not."""
    action = np.zeros((T, 7), np.float32)
    sign = 1.0 if hidden else -1.0
    action[3:, 1] = sign * 0.1 * np.arange(1, T - 2)
    state = np.zeros((T, 7), np.float32)
    return Rollout(
        hidden=hidden,
        signal=np.full(T, hidden, np.float32),
        stage=STAGES,
        world_stage=STAGES,
        action=action,
        state=state,
        images={"wrist": np.zeros((T, 8, 8, 3), np.uint8)},
        goal_divergence_mm={0: 0.0, 1: 300.0, 2: 0.0},
    )


class Stub:
    """A policy that goes its own expert's way when `follows`, the twin's otherwise, reading
    the hidden variable; or that always turns one way (`follows=None`)."""

    def __init__(self, follows: bool | None):
        self.follows = follows
        self.config = SimpleNamespace(horizon=H, action_dim=7)

    def predict_action_chunk(self, batch, noise):
        hidden = batch[OBS_PRIVILEGED][:, 0].numpy()
        if self.follows is None:
            sign = np.ones_like(hidden)
        else:
            sign = np.where(hidden == 1, 1.0, -1.0) * (1 if self.follows else -1)
        chunk = np.zeros((len(hidden), H, 7), np.float32)
        chunk[..., 1] = sign[:, None] * 0.1 * np.arange(1, H + 1)
        return torch.from_numpy(chunk), None


def test_queries_are_the_first_frames_of_the_deciding_stage_of_both_episodes():
    queries = decision_queries([(rollout(0), rollout(1))], stages=3, horizon=H)
    assert len(queries) == 2 * START_FRAMES
    assert {q.stage for q in queries} == {1}
    assert sorted(q.frame for q in queries) == sorted([3, 4, 5] * 2)
    first = queries[0]
    assert np.array_equal(first.own, first.rollout.action[3 : 3 + H])
    assert first.own.shape == first.other.shape == (H, 7)
    assert np.allclose(first.own[:, 1], -first.other[:, 1])


@pytest.mark.parametrize(("follows", "expected"), [(True, 1.0), (False, 0.0), (None, 0.5)])
def test_a_policy_scores_by_whose_expert_it_follows(follows, expected):
    queries = decision_queries([(rollout(0), rollout(1))], stages=3, horizon=H)
    result = probe_policy(Stub(follows), "battery_sorting", queries)
    assert result["decisions"]["rate"] == pytest.approx(expected)
    assert result["decisions"]["trials"] == 2 * START_FRAMES
    assert result["by_stage"]["1"]["phase"] == "adjusting"
    if follows is None:  # one way whatever it sees: all of one hidden value, none of the other
        assert {result["by_hidden"][h]["rate"] for h in ("0", "1")} == {0.0, 1.0}


def test_no_deciding_stage_is_an_error():
    a, b = rollout(0), rollout(1)
    a.goal_divergence_mm = b.goal_divergence_mm = {0: 0.0, 1: 0.0, 2: 0.0}
    with pytest.raises(ValueError, match="no stage decides"):
        probe_policy(Stub(True), "battery_sorting", decision_queries([(a, b)], 3, H))


def test_a_query_carries_the_privileged_signal_of_its_frame():
    turning = rollout(0)
    turning.signal = (np.arange(T) >= 4).astype(np.float32)  # e.g. the other battery now nearest
    queries = decision_queries([(turning, rollout(1))], stages=3, horizon=H)
    batch = query_batch(queries, "p")
    expected = [float(q.rollout.signal[q.frame]) for q in queries]
    assert batch[OBS_PRIVILEGED][:, 0].tolist() == expected
    assert {
        (q.frame, v) for q, v in zip(queries, expected, strict=True) if q.rollout is turning
    } == {
        (3, 0.0),
        (4, 1.0),
        (5, 1.0),
    }
