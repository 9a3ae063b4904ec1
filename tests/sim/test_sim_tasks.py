"""Task specs: phases from the shared vocabulary, the oracle rule as data, names checked."""

import dataclasses

import numpy as np
import pytest

from selvla.core.constants import PHASES, ROUTED_VIEWS
from selvla.core.errors import UnknownNameError
from selvla.sim import TASK_NAMES, get_task_spec, tasks
from selvla.sim.tasks import label_rule, label_rule_id, make_task


def test_task_names_are_the_contract():
    assert TASK_NAMES == ("battery_sorting", "wire_selection", "valve_operation")


@pytest.mark.parametrize("name", TASK_NAMES)
def test_spec_phases_come_from_the_vocabulary_and_match_the_plan(name):
    spec = get_task_spec(name)
    assert spec.name == name and spec.prompt and spec.subtasks and spec.max_steps > 0
    assert set(spec.phases) <= set(PHASES)
    task = make_task(name)
    assert tuple(stage.phase for stage in task.plan()) == spec.phases


@pytest.mark.parametrize("name", TASK_NAMES)
def test_oracle_labels_follow_the_rule(name):
    spec = get_task_spec(name)
    for phase in spec.phases:
        views = spec.informative_views(phase)
        assert set(views) <= set(ROUTED_VIEWS)
        labels = spec.oracle_labels(phase)
        assert labels.dtype == np.float32 and labels.shape == (len(ROUTED_VIEWS),)
        assert [bool(x) for x in labels] == [view in views for view in ROUTED_VIEWS]
    # The deciding view is informative in the deciding phase.
    assert spec.deciding_view in spec.informative_views(spec.probe_phase)


def test_unknown_task_lists_the_valid_names():
    with pytest.raises(UnknownNameError, match="did you mean 'wire_selection'") as info:
        get_task_spec("wire_selectoin")
    assert all(name in str(info.value) for name in TASK_NAMES)


def test_unknown_phase_is_an_error():
    with pytest.raises(UnknownNameError, match="approaching"):
        get_task_spec("battery_sorting").informative_views("rotating")


def test_the_label_rule_is_the_specs_oracle_and_its_id_follows_it(monkeypatch):
    rule = label_rule()
    assert list(rule) == list(TASK_NAMES)
    for name in TASK_NAMES:
        assert rule[name] == {p: list(v) for p, v in get_task_spec(name).oracle}
    before = label_rule_id()
    assert before == label_rule_id(TASK_NAMES) and len(before) == 10
    assert label_rule_id(["valve_operation"]) != before

    battery = get_task_spec("battery_sorting")

    class Changed(tasks.TASKS["battery_sorting"]):
        spec = dataclasses.replace(
            battery, oracle=(("approaching", ("external",)), *battery.oracle[1:])
        )

    monkeypatch.setitem(tasks.TASKS, "battery_sorting", Changed)
    assert label_rule_id() != before
