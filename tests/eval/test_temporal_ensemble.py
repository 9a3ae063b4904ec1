"""Temporal ensembling (ACT, Zhao et al. 2023) in the closed loop, against a policy whose chunks
are known: the executed action is the weighted mean of every kept prediction for the step, the
oldest weighted most; None keeps receding-horizon execution."""

import math

import numpy as np
import pytest
import torch
from eval_fakes import SPEC, FakeEnv

from selvla.core.errors import InvalidValueError
from selvla.eval.rollout import RolloutConfig, rollout_task

H, A, LENGTH = 4, 7, 6  # chunk length, action dim, FakeEnv's episode length


def prediction(query: int, offset: int) -> np.ndarray:
    """What the `query`-th chunk (0-based, one trial) predicts `offset` steps after its query."""
    return query + offset / 10 + np.arange(A) / 100


class ChunkPolicy:
    """Query q returns the chunk [prediction(q, k) for k < H], chosen with router weights
    [q, 1, 0]: every chunk and every prediction is distinct and known."""

    def __init__(self) -> None:
        self.calls = 0

    def reset(self) -> None:
        pass

    def predict_action_chunk(self, obs):
        chunk = torch.tensor(np.stack([prediction(self.calls, k) for k in range(H)]))
        weights = torch.tensor([[float(self.calls), 1.0, 0.0]])
        self.calls += 1
        return chunk[None].float(), weights


def run(**config):
    """One trial of FakeEnv (6 steps); returns the executed actions [T, A], the policy and the
    trial's result."""
    executed: list[np.ndarray] = []

    class RecordingEnv(FakeEnv):
        def step(self, action):
            executed.append(np.asarray(action, np.float64))
            return super().step(action)

    rollout = RolloutConfig(
        trials=1, image_size=16, views=("wrist", "thermal"), record_trials=0, **config
    )
    policy = ChunkPolicy()
    results, _ = rollout_task(
        policy,
        "fake",
        rollout,
        make_env=RecordingEnv,
        max_steps=50,
        prompt=SPEC.prompt,
        progress=False,
    )
    return np.stack(executed), policy, results[0]


def reference(t: int, m: float, every: int) -> np.ndarray:
    """ACT's a_t = Σ_i w_i a_t^(i) / Σ_i w_i, w_i = exp(-m i), over the chunks queried at steps
    s = 0, every, 2 every, ... with s ≤ t < s + H, ordered oldest first (i = 0 the oldest)."""
    starts = [s for s in range(0, t + 1, every) if t < s + H]
    predictions = [prediction(s // every, t - s) for s in starts]
    weights = [math.exp(-m * i) for i in range(len(starts))]
    return sum(w * p for w, p in zip(weights, predictions, strict=True)) / sum(weights)


@pytest.mark.parametrize("m", [0.01, 0.5, 0.0, -0.5])
def test_executed_action_is_the_weighted_mean_of_the_predictions_for_the_step(m):
    executed, policy, result = run(execute_steps=1, temporal_ensemble=m)
    assert policy.calls == LENGTH == result.steps  # queried every step
    expected = np.stack([reference(t, m, every=1) for t in range(LENGTH)])
    np.testing.assert_allclose(executed, expected, atol=1e-5)
    # e.g. step 1 with m = 0.5: chunk 0 says 0.1, chunk 1 says 1.0 → (0.1 + e^-0.5) / (1 + e^-0.5)
    if m == 0.5:
        w = math.exp(-0.5)
        assert executed[1, 0] == pytest.approx((0.1 + w * 1.0) / (1 + w), abs=1e-6)


def test_a_large_m_executes_the_oldest_prediction_and_a_large_negative_m_the_newest():
    oldest, _, _ = run(execute_steps=1, temporal_ensemble=1e6)
    # The oldest chunk still covering step t was queried at max(0, t - H + 1).
    expected = [prediction(max(0, t - H + 1), t - max(0, t - H + 1)) for t in range(LENGTH)]
    np.testing.assert_allclose(oldest, np.stack(expected), atol=1e-5)
    newest, _, _ = run(execute_steps=1, temporal_ensemble=-1e6)  # no overflow either way
    np.testing.assert_allclose(
        newest, np.stack([prediction(t, 0) for t in range(LENGTH)]), atol=1e-5
    )


def test_queries_every_execute_steps_and_ensembles_the_overlapping_chunks():
    executed, policy, _ = run(execute_steps=2, temporal_ensemble=0.5)
    assert policy.calls == LENGTH // 2
    expected = np.stack([reference(t, 0.5, every=2) for t in range(LENGTH)])
    np.testing.assert_allclose(executed, expected, atol=1e-5)


def test_a_chunk_shorter_than_execute_steps_is_requeried_when_it_runs_out():
    executed, policy, _ = run(execute_steps=5, temporal_ensemble=0.01)
    # Chunk 0 covers steps 0..3; step 4 has no prediction, so the policy is asked again there.
    assert policy.calls == 2
    expected = [prediction(0, t) for t in range(H)] + [prediction(1, 0), prediction(1, 1)]
    np.testing.assert_allclose(executed, np.stack(expected), atol=1e-5)


def test_none_is_receding_horizon_execution():
    executed, policy, _ = run(execute_steps=2, temporal_ensemble=None)
    assert policy.calls == LENGTH // 2
    expected = np.stack([prediction(t // 2, t % 2) for t in range(LENGTH)])
    np.testing.assert_allclose(executed, expected, atol=1e-6)


def test_the_newest_chunks_router_weights_are_logged():
    _, _, result = run(execute_steps=1, temporal_ensemble=0.01)
    # Logged after step t, whose newest chunk is query t.
    np.testing.assert_array_equal(result.weights[:, 0], np.arange(LENGTH))


@pytest.mark.parametrize("m", [math.nan, math.inf, -math.inf, "0.01", True])
def test_a_bad_coefficient_is_refused_with_its_name(m):
    with pytest.raises(InvalidValueError, match=r"temporal_ensemble=.*finite coefficient"):
        RolloutConfig(temporal_ensemble=m)


def test_eval_cli_passes_the_coefficient(monkeypatch):
    from selvla.eval import cli

    seen = {}
    monkeypatch.setattr(cli, "evaluate_run", lambda *a, **kw: seen.update(kw) or {})
    monkeypatch.setattr(cli, "to_markdown", lambda *a, **kw: "")
    cli.main(["--run", "r", "--temporal-ensemble", "0.1", "--execute-steps", "2"])
    assert seen["temporal_ensemble"] == 0.1 and seen["execute_steps"] == 2
    cli.main(["--run", "r"])  # the default execution: ensembled, a query every step
    assert seen["temporal_ensemble"] == 0.01 and seen["execute_steps"] == 1
    cli.main(["--run", "r", "--temporal-ensemble", "off", "--execute-steps", "8"])
    assert seen["temporal_ensemble"] is None and seen["execute_steps"] == 8


@pytest.mark.parametrize("text", ["of", "nan", "inf"])
def test_eval_cli_names_a_bad_coefficient(capsys, text):
    from selvla.eval import cli

    with pytest.raises(SystemExit):
        cli.main(["--run", "r", "--temporal-ensemble", text])
    message = f"{text!r}: expected a finite coefficient m (ACT uses 0.01) or 'off'"
    assert message in capsys.readouterr().err


def test_pipeline_records_the_coefficient_only_when_set(tmp_path):
    # Roots claimed before the field existed must still resume: None adds no key.
    from selvla.study.pipeline import Pipeline, PipelineConfig

    common = dict(root=tmp_path, tasks=("battery_sorting",), episodes_per_task=1, image_size=64)
    off = PipelineConfig(presets=(), temporal_ensemble=None, execute_steps=1, **common)
    on = Pipeline(PipelineConfig(presets=(), **common))._describe()  # the default: ensembled
    assert "temporal_ensemble" not in Pipeline(off)._describe() and on["temporal_ensemble"] == 0.01
    assert {k: v for k, v in on.items() if k != "temporal_ensemble"} == Pipeline(off)._describe()
    with pytest.raises(InvalidValueError, match="temporal_ensemble=nan"):
        PipelineConfig(presets=(), temporal_ensemble=math.nan, **common)


def test_eval_cli_evaluates_an_exported_policy_beside_the_final_ones_results(monkeypatch):
    from selvla.eval import cli

    seen = {}
    monkeypatch.setattr(cli, "evaluate_run", lambda *a, **kw: seen.update(kw) or {})
    monkeypatch.setattr(cli, "to_markdown", lambda *a, **kw: "")
    cli.main(["--run", "r", "--policy-step", "5000"])
    assert seen["policy_step"] == 5000 and seen["out_dir"] == "r/eval/step_005000"
    cli.main(["--run", "r"])
    assert seen["policy_step"] is None and seen["out_dir"] is None
    with pytest.raises(InvalidValueError, match="--policy-step choose a local policy"):
        cli.main(["--server", "ws://127.0.0.1:9", "--out", "o", "--policy-step", "5000"])


def test_the_gripper_can_follow_the_newest_chunk_while_the_joints_are_ensembled():
    from selvla.core.constants import GRIPPER

    executed, _, _ = run(execute_steps=1, temporal_ensemble=0.5, gripper_newest=True)
    ensembled = np.stack([reference(t, 0.5, every=1) for t in range(LENGTH)])
    joints = [i for i in range(A) if i != GRIPPER]
    np.testing.assert_allclose(executed[:, joints], ensembled[:, joints], atol=1e-5)
    newest = np.stack([prediction(t, 0) for t in range(LENGTH)])  # queried at t, offset 0
    np.testing.assert_allclose(executed[:, GRIPPER], newest[:, GRIPPER], atol=1e-5)
    with pytest.raises(InvalidValueError, match="gripper_newest needs temporal ensembling"):
        RolloutConfig(temporal_ensemble=None, gripper_newest=True)


def test_the_gripper_newest_setting_reaches_the_evaluation(monkeypatch, tmp_path):
    from selvla.eval import cli
    from selvla.study import competence

    seen = {}
    monkeypatch.setattr(cli, "evaluate_run", lambda *a, **kw: seen.update(kw) or {})
    monkeypatch.setattr(cli, "to_markdown", lambda *a, **kw: "")
    cli.main(["--run", "r", "--gripper-newest"])
    assert seen["gripper_newest"] is True
    names = ["demos_200_steps_20k", "demos_200_steps_20k_gripper_newest"]
    setups = competence.arm_setups(tmp_path, names, competence.Recipe(), 2, ("battery_sorting",))
    plain, newest = (s.pipeline.config for s in setups)
    assert newest.gripper_newest and not plain.gripper_newest
    assert newest.runs_dir == plain.runs_dir and not setups[1].trains  # evaluates its run
    assert "gripper_newest" not in setups[0].pipeline._describe()  # roots claimed before resume
