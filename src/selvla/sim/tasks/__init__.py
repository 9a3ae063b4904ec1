"""The three tasks of the work cell, one module each; `make_task(name)` builds one."""

from selvla.core.errors import check_name
from selvla.sim.tasks.base import Task, TaskSpec
from selvla.sim.tasks.battery_sorting import BatterySorting
from selvla.sim.tasks.valve_operation import ValveOperation
from selvla.sim.tasks.wire_selection import WireSelection

TASKS: dict[str, type[Task]] = {
    "battery_sorting": BatterySorting,
    "wire_selection": WireSelection,
    "valve_operation": ValveOperation,
}


def make_task(name: str) -> Task:
    """A fresh task instance; an unknown name raises listing the valid ones."""
    return TASKS[check_name("task", name, TASKS)]()


def task_spec(name: str) -> TaskSpec:
    return TASKS[check_name("task", name, TASKS)].spec
