"""The decision map: its measurement finds where the hidden variable decides, and every task's
oracle camera rule covers the committed map (`results/decision_map.json`)."""

import json
from pathlib import Path

import numpy as np
import pytest

from selvla.sim import TASK_NAMES, get_task_spec, make_env
from selvla.sim.decisions import (
    PAPER_PHASES,
    expert_rollout,
    phase_summary,
    ridge_accuracy,
    rule_gaps,
    stage_rows,
)

MAP = Path(__file__).resolve().parents[2] / "results" / "decision_map.json"


@pytest.fixture(scope="module")
def committed_map():
    if not MAP.exists():
        pytest.fail(f"{MAP} is missing: run `selvla sim decisions`")
    return json.loads(MAP.read_text())


@pytest.mark.parametrize("task", TASK_NAMES)
def test_the_map_covers_every_stage_of_the_current_plan(committed_map, task):
    spec = get_task_spec(task)
    entry = committed_map[task]
    assert [row["phase"] for row in entry["stages"]] == list(spec.phases)
    assert set(entry["phases"]) == set(spec.phases)
    assert any(row["decides"] for row in entry["stages"]), "no stage decides: the task is blind"


@pytest.mark.parametrize("task", TASK_NAMES)
def test_the_oracle_rule_marks_the_deciding_view_where_the_map_needs_it(committed_map, task):
    """Where the hidden variable decides the action and the deciding view shows it (and in the
    paper's phases), the oracle rule marks that view: labels follow the decision."""
    spec = get_task_spec(task)
    missing = {}
    for phase, row in committed_map[task]["phases"].items():
        needs = set(row["needs"]) | {v for v, p in PAPER_PHASES[task].items() if phase in p}
        gap = needs - set(spec.informative_views(phase))
        if gap:
            missing[phase] = sorted(gap)
    assert not missing, f"{task}: the oracle rule misses {missing}"


def _pair(task, seed):
    env, twin = make_env(task, views=()), make_env(task, views=())
    try:
        return expert_rollout(env, seed, 0, twin), expert_rollout(env, seed, 1, twin)
    finally:
        env.close()
        twin.close()


@pytest.mark.parametrize(
    ("task", "deciding", "not_deciding"),
    [
        ("battery_sorting", {"transporting"}, {"approaching", "adjusting", "lifting", "placing"}),
        ("wire_selection", {"transporting"}, {"approaching", "grasping", "lifting", "placing"}),
        ("valve_operation", {"adjusting"}, {"approaching", "rotating", "pressing"}),
    ],
)
def test_paired_layouts_find_where_the_hidden_variable_decides(task, deciding, not_deciding):
    rows = stage_rows(task, [_pair(task, seed=0)])
    decides = {row["phase"] for row in rows if row["decides"]}
    assert deciding <= decides and not (not_deciding & decides), decides
    first = {row["phase"]: row for row in reversed(rows[:8])}
    # Before the decision the two experts move identically; after it they are apart.
    assert first["approaching"]["action_mm"] < 1.0
    decided = next(row for row in rows if row["decides"])
    assert decided["goal_mm"] > 100.0 and decided["action_mm"] > 50.0


def test_phase_summary_needs_the_deciding_view_only_where_it_shows():
    task = "wire_selection"
    spec = get_task_spec(task)
    blind = dict.fromkeys(("wrist", "external", "thermal", "tactile", "state"), 0.5)
    stages = [
        {
            "phase": phase,
            "decides": phase == "transporting",
            "probe_start": {**blind, "tactile": 1.0} if phase != "approaching" else blind,
        }
        for phase in spec.phases
    ]
    summary = phase_summary(task, stages)
    assert summary["transporting"]["decides"] and summary["transporting"]["needs"] == ["tactile"]
    assert summary["approaching"]["needs"] == [] and summary["grasping"]["needs"] == ["tactile"]
    assert summary["placing"]["needs"] == []
    gaps = rule_gaps(summary)
    assert set(gaps) <= {"transporting"}


def test_the_ridge_probe_reads_a_signal_and_not_noise():
    rng = np.random.default_rng(0)
    y_train, y_test = rng.integers(0, 2, 200), rng.integers(0, 2, 200)
    x_train, x_test = rng.normal(size=(200, 50)), rng.normal(size=(200, 50))
    assert 0.35 < ridge_accuracy(x_train, y_train, x_test, y_test) < 0.65
    x_train[:, 7] += 3.0 * y_train
    x_test[:, 7] += 3.0 * y_test
    assert ridge_accuracy(x_train, y_train, x_test, y_test) > 0.9
