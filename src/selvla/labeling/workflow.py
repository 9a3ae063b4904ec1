"""A task's workflow: its phases in strict order and, per phase, which routed cameras matter.

The workflow is the labeler's whole knowledge of a task: the prompt describes it to the VLM, the
decoder enforces its order, and its per-phase camera rule turns phases into camera labels. Three
workflows for the simulated tasks ship as YAML beside this module; users pass their own file.
It knows nothing of the simulator (a test checks the shipped files against it) or of models.
"""

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from selvla.core.constants import PHASES, ROUTED_VIEWS
from selvla.core.errors import InvalidValueError, UnknownNameError, check_name

GRIPPER_STATES = ("open", "closed", "closing", "opening")
"""What the gripper does during a phase, as the prompt tells the VLM."""


@dataclass(frozen=True)
class PhaseStep:
    """One step of a workflow.

    Attributes:
        name: a phase name from `selvla.core.constants.PHASES`; a name may recur in a workflow
            (two batteries are each approached), the step's position tells them apart.
        behaviour: what the robot does, one sentence for the prompt.
        gripper: one of `GRIPPER_STATES`.
        movement: dominant direction of motion, e.g. "horizontal", "vertical", "none".
        cameras: routed views informative in this step; the camera-label rule.
    """

    name: str
    behaviour: str
    gripper: str
    movement: str
    cameras: tuple[str, ...]

    def __post_init__(self) -> None:
        check_name("phase", self.name, PHASES)
        check_name("gripper state", self.gripper, GRIPPER_STATES)
        if not self.behaviour.strip():
            raise InvalidValueError(f"phase {self.name!r}: behaviour must be a non-empty sentence")
        if not self.movement.strip():
            raise InvalidValueError(f"phase {self.name!r}: movement must be non-empty")


@dataclass(frozen=True)
class Workflow:
    """The ordered steps of one task and the routed views its camera labels cover.

    Attributes:
        task: task name, matched against the dataset's episode task names.
        description: one paragraph about the goal, shown to the VLM beside the episode prompt.
        steps: the phases in strict order; no step may be skipped or revisited.
        views: routed views in the order of `annotation.cameras.<source>`.
    """

    task: str
    description: str
    steps: tuple[PhaseStep, ...]
    views: tuple[str, ...] = ROUTED_VIEWS

    def __post_init__(self) -> None:
        if not self.task:
            raise InvalidValueError("workflow task name must be non-empty")
        if not self.steps:
            raise InvalidValueError(f"workflow {self.task!r}: expected at least one phase")
        if len(set(self.views)) != len(self.views) or not self.views:
            raise InvalidValueError(
                f"workflow {self.task!r}: views must be distinct and non-empty, got {self.views}"
            )
        for step in self.steps:
            for view in step.cameras:
                check_name(f"camera of phase {step.name!r}", view, self.views)

    @property
    def phase_names(self) -> tuple[str, ...]:
        """The phase name of every step, in order (names may repeat)."""
        return tuple(step.name for step in self.steps)

    @property
    def distinct_phases(self) -> tuple[str, ...]:
        """Each phase name once, in order of first appearance: the answer's phase enum."""
        return tuple(dict.fromkeys(self.phase_names))

    def camera_matrix(self) -> np.ndarray:
        """The camera rule as a (S steps, V views) float32 matrix in {0, 1}."""
        matrix = np.zeros((len(self.steps), len(self.views)), np.float32)
        for s, step in enumerate(self.steps):
            for view in step.cameras:
                matrix[s, self.views.index(view)] = 1.0
        return matrix

    def cameras_of_phase(self, name: str) -> tuple[str, ...]:
        """Informative views of a phase name (the union over its steps when it recurs)."""
        check_name(f"phase of workflow {self.task!r}", name, self.distinct_phases)
        views = {v for step in self.steps if step.name == name for v in step.cameras}
        return tuple(v for v in self.views if v in views)

    def camera_labels(self, steps: np.ndarray) -> np.ndarray:
        """Camera labels of a step sequence: int[T] step indices → float32[T, V]."""
        steps = np.asarray(steps)
        if steps.size and (steps.min() < 0 or steps.max() >= len(self.steps)):
            raise InvalidValueError(
                f"workflow {self.task!r}: step indices must lie in [0, {len(self.steps)}), "
                f"got [{steps.min()}, {steps.max()}]"
            )
        return self.camera_matrix()[steps.astype(np.int64)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "description": self.description,
            "views": list(self.views),
            "phases": [
                {
                    "name": s.name,
                    "behaviour": s.behaviour,
                    "gripper": s.gripper,
                    "movement": s.movement,
                    "cameras": list(s.cameras),
                }
                for s in self.steps
            ],
        }

    @classmethod
    def from_dict(cls, data: Any, origin: str = "workflow") -> "Workflow":
        """Build from parsed YAML; `origin` names the file in error messages."""
        if not isinstance(data, dict):
            raise InvalidValueError(f"{origin}: expected a mapping, got {type(data).__name__}")
        for key in ("task", "phases"):
            if key not in data:
                raise InvalidValueError(f"{origin}: missing key {key!r}")
        phases = data["phases"]
        if not isinstance(phases, list):
            raise InvalidValueError(f"{origin}: 'phases' must be a list")
        steps = []
        for i, phase in enumerate(phases):
            if not isinstance(phase, dict) or "name" not in phase:
                raise InvalidValueError(f"{origin}: phase {i} must be a mapping with a 'name'")
            cameras = phase.get("cameras") or []
            if isinstance(cameras, str):
                cameras = [cameras]
            steps.append(
                PhaseStep(
                    name=str(phase["name"]),
                    behaviour=str(phase.get("behaviour", "")),
                    gripper=str(phase.get("gripper", "")),
                    movement=str(phase.get("movement", "")),
                    cameras=tuple(str(c) for c in cameras),
                )
            )
        return cls(
            task=str(data["task"]),
            description=str(data.get("description", "")).strip(),
            steps=tuple(steps),
            views=tuple(data.get("views", ROUTED_VIEWS)),
        )


def builtin_names() -> list[str]:
    """Tasks whose workflow ships with the package."""
    folder = resources.files("selvla.labeling") / "workflows"
    return sorted(
        p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml")
    )


def builtin_workflow(task: str) -> Workflow:
    """The shipped workflow of a simulated task."""
    check_name("workflow", task, builtin_names())
    text = (resources.files("selvla.labeling") / "workflows" / f"{task}.yaml").read_text()
    return Workflow.from_dict(yaml.safe_load(text), origin=f"workflows/{task}.yaml")


def load_workflow(name_or_path: str | Path) -> Workflow:
    """A workflow from a YAML file, or the shipped one when given a task name."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise InvalidValueError(f"workflow file {path} does not exist")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            raise InvalidValueError(f"workflow file {path}: invalid YAML: {error}") from None
        return Workflow.from_dict(data, origin=str(path))
    try:
        return builtin_workflow(str(name_or_path))
    except UnknownNameError as error:
        raise UnknownNameError(f"{error} (or pass a path to a .yaml file)") from None
