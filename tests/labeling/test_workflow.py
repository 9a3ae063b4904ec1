import numpy as np
import pytest
import yaml

from selvla.core.constants import PHASES, ROUTED_VIEWS
from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.labeling.workflow import Workflow, builtin_names, builtin_workflow, load_workflow

SIM_TASKS = ("battery_sorting", "wire_selection", "valve_operation")


def test_three_workflows_ship_and_load():
    assert builtin_names() == sorted(SIM_TASKS)
    for task in SIM_TASKS:
        workflow = builtin_workflow(task)
        assert workflow.task == task and workflow.views == ROUTED_VIEWS
        assert all(step.name in PHASES for step in workflow.steps)


def test_camera_rule_and_repeated_phases(toy_workflow):
    assert toy_workflow.phase_names[0] == toy_workflow.phase_names[-1] == "approaching"
    assert toy_workflow.distinct_phases == ("approaching", "grasping", "transporting", "releasing")
    labels = toy_workflow.camera_labels(np.array([0, 1, 2, 3, 4]))
    assert labels.dtype == np.float32
    assert labels.tolist() == [[1, 1, 0], [0, 0, 1], [1, 0, 0], [0, 0, 0], [1, 0, 0]]
    assert toy_workflow.cameras_of_phase("approaching") == ("external", "thermal")


def test_round_trip_through_yaml(tmp_path, toy_workflow):
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(toy_workflow.to_dict()))
    assert load_workflow(path) == toy_workflow


def test_bad_workflows_are_named(tmp_path):
    base = builtin_workflow("battery_sorting").to_dict()
    bad_phase = {**base, "phases": [{**base["phases"][0], "name": "aproaching"}]}
    with pytest.raises(UnknownNameError, match="did you mean 'approaching'"):
        Workflow.from_dict(bad_phase)
    bad_camera = {**base, "phases": [{**base["phases"][0], "cameras": ["thermals"]}]}
    with pytest.raises(UnknownNameError, match="thermals"):
        Workflow.from_dict(bad_camera)
    with pytest.raises(InvalidValueError, match="missing key 'phases'"):
        Workflow.from_dict({"task": "x"}, origin="x.yaml")
    with pytest.raises(UnknownNameError, match="or pass a path"):
        load_workflow("battery_sortin")
    broken = tmp_path / "broken.yaml"
    broken.write_text("task: [unclosed")
    with pytest.raises(InvalidValueError, match="invalid YAML"):
        load_workflow(broken)
    with pytest.raises(InvalidValueError, match="does not exist"):
        load_workflow(tmp_path / "missing.yaml")


@pytest.mark.parametrize("task", SIM_TASKS)
def test_shipped_workflows_match_the_simulator(task):
    """The labeler's phase order and camera rule are the simulator's (its oracle labels)."""
    sim = pytest.importorskip("selvla.sim")
    if task not in getattr(sim, "TASK_NAMES", ()):
        pytest.skip(f"selvla.sim has no task {task!r} yet")
    spec = sim.get_task_spec(task)
    workflow = builtin_workflow(task)
    assert workflow.phase_names == tuple(spec.phases)
    for step in workflow.steps:
        assert set(step.cameras) == set(spec.informative_views(step.name)), step.name
