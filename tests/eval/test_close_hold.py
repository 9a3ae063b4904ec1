"""The blocking close: the arm holds its joint targets while the jaw closes, as the
demonstrations' expert does, then the policy's actions resume."""

import numpy as np
import pytest

from selvla.core.constants import GRIPPER
from selvla.core.errors import InvalidValueError
from selvla.eval.rollout import CloseHold, RecedingHorizon, RolloutConfig, chunk_executor


def chunk(start: int, gripper: list[float]) -> np.ndarray:
    """[len(gripper), 7]: joint targets start, start + 1, ... on every joint, and `gripper`."""
    actions = np.repeat(np.arange(start, start + len(gripper), dtype=np.float32)[:, None], 7, 1)
    actions[:, GRIPPER] = gripper
    return actions


def executed(executor, chunks: list[np.ndarray], steps: int) -> np.ndarray:
    """[steps, 7]: the actions `executor` gives, fed `chunks` in order whenever it is due."""
    queue, actions = list(chunks), []
    for step in range(steps):
        if executor.due(step):
            executor.add(step, queue.pop(0))
        actions.append(executor.action(step))
    return np.stack(actions)


def test_the_arm_keeps_the_closing_steps_targets_for_the_hold():
    # Open for 2 steps, then closed: the close comes on step 2, at joint targets 2.
    hold = CloseHold(RecedingHorizon(8), steps=3)
    actions = executed(hold, [chunk(0, [0, 0, 1, 1, 1, 1, 1, 0])], steps=8)
    assert actions[:, 0].tolist() == [0, 1, 2, 2, 2, 5, 6, 7]
    assert actions[:, GRIPPER].tolist() == [0, 0, 1, 1, 1, 1, 1, 0]


def test_a_new_close_after_an_open_holds_again_and_a_closed_command_does_not():
    hold = CloseHold(RecedingHorizon(10), steps=2)
    actions = executed(hold, [chunk(0, [1, 1, 1, 0, 0, 1, 1, 1, 1, 1])], steps=10)
    assert actions[:, 0].tolist() == [0, 0, 2, 3, 4, 5, 5, 7, 8, 9]


def test_chunks_keep_coming_during_the_hold():
    # Receding horizon of 2: one query every 2 steps, held or not.
    hold = CloseHold(RecedingHorizon(2), steps=4)
    chunks = [chunk(10 * q, [1.0, 1.0]) for q in range(4)]
    actions = executed(hold, chunks, steps=8)
    # Held on chunk 0's first target through chunk 1; chunks 2 and 3 execute as predicted.
    assert actions[:, 0].tolist() == [0, 0, 0, 0, 20, 21, 30, 31]


def test_zero_steps_is_no_hold_and_bad_values_are_refused():
    assert not isinstance(chunk_executor(1, 0.01, close_hold=0), CloseHold)
    assert isinstance(chunk_executor(1, 0.01, close_hold=5), CloseHold)
    for bad in (-1, 2.5, True):
        with pytest.raises(InvalidValueError, match=r"close_hold=.*whole number"):
            RolloutConfig(close_hold=bad)


def test_eval_cli_passes_the_hold(monkeypatch):
    from selvla.eval import cli

    seen = {}
    monkeypatch.setattr(cli, "evaluate_run", lambda *a, **kw: seen.update(kw) or {})
    monkeypatch.setattr(cli, "to_markdown", lambda *a, **kw: "")
    cli.main(["--run", "r", "--close-hold", "10"])
    assert seen["close_hold"] == 10
    cli.main(["--run", "r"])
    assert seen["close_hold"] == 0


def test_pipeline_records_the_hold_only_when_set(tmp_path):
    # Roots claimed before the field existed must still resume: 0 adds no key.
    from selvla.study.pipeline import Pipeline, PipelineConfig

    common = dict(root=tmp_path, tasks=("battery_sorting",), episodes_per_task=1, image_size=64)
    off = Pipeline(PipelineConfig(presets=(), **common))._describe()
    on = Pipeline(PipelineConfig(presets=(), close_hold=10, **common))._describe()
    assert "close_hold" not in off and on == {**off, "close_hold": 10}
