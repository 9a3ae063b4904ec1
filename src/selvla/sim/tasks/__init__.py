"""The three tasks of the work cell, one module each; `make_task(name)` builds one."""

import hashlib
import json
from collections.abc import Iterable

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


def label_rule(tasks: Iterable[str] | None = None) -> dict[str, dict[str, list[str]]]:
    """The oracle camera-label rule of `tasks` (default: all): task → phase → active views."""
    return {
        name: {phase: list(views) for phase, views in task_spec(name).oracle}
        for name in (TASKS if tasks is None else tasks)
    }


def label_rule_id(tasks: Iterable[str] | None = None) -> str:
    """A short digest of `label_rule(tasks)`: results and datasets record it, so labels made
    under one rule are never read as another's (the transporting rule of results/decision_map
    changed it once)."""
    text = json.dumps(label_rule(tasks), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]
