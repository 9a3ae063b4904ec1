"""What every task module provides: its spec (prompt, phases, oracle rule) and its behaviour.

Owns the `TaskSpec` data, the `Stage` a scripted expert executes, the `Task` base class and small
MuJoCo helpers that tasks share (placing free bodies, contact tests). A task module knows its
objects, its randomised layout, its success predicates and its expert plan; it knows nothing of
rendering, Gymnasium or datasets.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from selvla.core.constants import PHASES, ROUTED_VIEWS
from selvla.core.errors import InvalidValueError, check_name
from selvla.sim import robot
from selvla.sim.thermal import AMBIENT_C

PICK_AND_PLACE_PHASES = (
    "approaching",
    "adjusting",
    "grasping",
    "lifting",
    "transporting",
    "placing",
    "releasing",
)
"""The phases of moving one object; tasks that move two objects in turn repeat them."""

SEGMENT = len(PICK_AND_PLACE_PHASES)
"""Stages of a pick-and-place plan per object: one per phase of `PICK_AND_PLACE_PHASES`."""
_GRASPING, _LIFTING, _TRANSPORTING, _PLACING = (
    PICK_AND_PLACE_PHASES.index(phase)
    for phase in ("grasping", "lifting", "transporting", "placing")
)


@dataclass(frozen=True)
class TaskSpec:
    """The public description of a task.

    Attributes:
        name: task name, e.g. "battery_sorting".
        prompt: the natural-language instruction given to the policy.
        phases: the workflow in execution order; a phase recurs for each object handled
            (battery and wire tasks handle two objects in turn). Names come from `PHASES`.
        oracle: (phase, informative routed views) pairs: the oracle camera-label rule.
        subtasks: names of the sub-tasks scored by success, in order.
        max_steps: control steps (15 Hz) after which an episode is truncated.
        probe_phase: the deciding phase: the hidden variable must be read from an auxiliary
            sensor in it, and the expert's motion in it does not depend on the variable.
        deciding_view: the auxiliary view that decides the hidden variable in `probe_phase`.
        hidden: what the hidden variable is, in words.
        events: the sub-tasks scored as events, latched once they happen (the button held for
            1.3 s); every other sub-task is an outcome, read at the episode's end (a battery in
            the bin), so undoing it before the end loses it. An evaluator on the real cell
            scores the same way: it sees the button held, and checks the bin afterwards.
    """

    name: str
    prompt: str
    phases: tuple[str, ...]
    oracle: tuple[tuple[str, tuple[str, ...]], ...]
    subtasks: tuple[str, ...]
    max_steps: int
    probe_phase: str
    deciding_view: str
    hidden: str
    events: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for phase in self.phases:
            check_name("phase", phase, PHASES)
        rule = dict(self.oracle)
        missing = sorted(set(self.phases) - set(rule))
        if missing:
            raise InvalidValueError(f"task {self.name}: no oracle rule for phases {missing}")
        for views in rule.values():
            for view in views:
                check_name("routed view", view, ROUTED_VIEWS)
        check_name("probe phase", self.probe_phase, self.phases)
        check_name("deciding view", self.deciding_view, ROUTED_VIEWS)
        if self.max_steps <= 0:
            raise InvalidValueError(f"task {self.name}: max_steps must be > 0")
        for event in self.events:
            check_name(f"event sub-task of task {self.name}", event, self.subtasks)

    def subtask_kind(self, subtask: str) -> str:
        """How `subtask` is scored: "event" (latched when it happens) or "outcome" (read at
        the end)."""
        check_name(f"sub-task of task {self.name}", subtask, self.subtasks)
        return "event" if subtask in self.events else "outcome"

    def informative_views(self, phase: str) -> tuple[str, ...]:
        """The routed views the oracle rule marks informative in `phase`."""
        check_name(f"phase of task {self.name}", phase, dict(self.oracle))
        return dict(self.oracle)[phase]

    def oracle_labels(self, phase: str) -> np.ndarray:
        """float32[len(ROUTED_VIEWS)] multi-hot labels of `phase`, ordered as ROUTED_VIEWS."""
        views = self.informative_views(phase)
        return np.array([view in views for view in ROUTED_VIEWS], dtype=np.float32)


ToolGoal = Callable[[mujoco.MjModel, mujoco.MjData], tuple[np.ndarray, float]]
"""(model, data) at the start of a stage → tool position float64[3] (m) and yaw (rad)."""


@dataclass(frozen=True)
class Stage:
    """One step of an expert plan.

    Attributes:
        phase: the phase name this stage is annotated with.
        goal: where the tool goes, computed from the privileged state when the stage starts;
            None keeps the previous goal (gripper-only stages).
        gripper: gripper command during the stage, 0 = open, 1 = closed.
        steps: minimum control steps the stage lasts (its exact length for gripper stages).
        clearance: for moves, the tool first rises to at least this height (m) and travels at
            it, so it never sweeps through a wall; None moves in a straight line.
        until: for hold stages, the stage ends when this predicate holds (or at the timeout).
        turn: if non-zero, the tool turns by exactly this yaw (rad) from its previous goal and
            the goal's own yaw is ignored (a valve must turn one way, not the nearest way).
    """

    phase: str
    goal: ToolGoal | None
    gripper: float
    steps: int = 1
    clearance: float | None = None
    until: Callable[[mujoco.MjModel, mujoco.MjData], bool] | None = None
    turn: float = 0.0


class Task:
    """Base of a task: subclasses define the spec, the objects and the behaviour.

    `hidden_value` is the episode's hidden variable, 0 or 1 (e.g. whether the first-picked
    battery is hot); only the auxiliary sensor of `spec.deciding_view` shows it.
    """

    spec: TaskSpec

    def __init__(self) -> None:
        self.hidden_value = 0
        self._happened: set[str] = set()

    def objects_xml(self) -> str:
        """Worldbody XML of the task's objects."""
        raise NotImplementedError

    def bind(self, model: mujoco.MjModel) -> None:
        """Look up ids in the compiled model (called once after compiling)."""
        self.model = model

    def initialize_episode(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        rng: np.random.Generator,
        hidden: int | None = None,
    ) -> None:
        """Randomise the layout and the hidden variable; all randomness from `rng`."""
        raise NotImplementedError

    def geom_temperature(self, model: mujoco.MjModel) -> np.ndarray:
        """float64[ngeom] °C of every geom for this episode: ambient, the arm warm, plus what
        the task heats."""
        temperature = np.full(model.ngeom, AMBIENT_C)
        temperature[robot.robot_geoms(model)] = robot.MOTOR_C
        return temperature

    def subtask_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, bool]:
        """Sub-task name → whether it holds now, from the current state (events not latched;
        `score` latches them)."""
        raise NotImplementedError

    def reset_score(self) -> None:
        """Forget the events of the previous episode (the env calls it at reset)."""
        self._happened = set()

    def happened(self, subtask: str) -> bool:
        """Whether the event `subtask` has held at some scored step of this episode."""
        return subtask in self._happened

    def score(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, bool]:
        """Sub-task name → success so far: an event once it has held at any step, an outcome if
        it holds now. Call once per step, after `after_step`."""
        now = self.subtask_success(model, data)
        self._happened |= {name for name in self.spec.events if now[name]}
        return {name: now[name] or name in self._happened for name in self.spec.subtasks}

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Update per-step bookkeeping (e.g. how long a button has been held)."""

    def gripping(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Whether both fingers touch one of the objects the workflow grasps (`gripped`)."""
        raise NotImplementedError

    def progress(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """Measures of how far the world is towards what the sub-tasks check, named with their
        unit (`INFO_PROGRESS`); an evaluation keeps each one's maximum over an episode. A task
        whose sub-tasks are plain outcomes (an object in its bin) has none."""
        return {}

    def places(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, str]:
        """Where the object of each pick-and-place sub-task is now, sub-task → one of `PLACES`
        (`place`; `INFO_PLACES`). A task without such sub-tasks has none."""
        return {}

    def privileged_signal(self, model: mujoco.MjModel, data: mujoco.MjData) -> int:
        """The hidden variable as a perfect sensor of `spec.deciding_view` reports it now, 0 or
        1: what the skill ceiling reads (`INFO_PRIVILEGED_SIGNAL`). The episode's
        `hidden_value` unless the sensor would show something that changes with the world."""
        return self.hidden_value

    def plan(self) -> list[Stage]:
        """The expert's stages, in order; goals read the state lazily when a stage starts."""
        raise NotImplementedError

    def resume(self, model: mujoco.MjModel, data: mujoco.MjData, index: int, strayed: bool) -> int:
        """The stage of `plan()` the world state calls for while the expert is in stage
        `index`: `index` itself unless the world contradicts it (an object dropped, a grip lost,
        work already done). `strayed`: the tool is off the expert's path, so another actor moved
        it and may have done work the expert did not. Only the recovering expert asks
        (`selvla.sim.recovering_expert`); a task that knows no world progress keeps `index`."""
        return index


@dataclass(frozen=True)
class Carried:
    """What the world shows of one object of a pick-and-place plan (`carried`)."""

    placed: bool
    """It is already where it belongs (its sub-task holds)."""
    held: bool
    """Both fingers touch it."""
    lifted: bool
    """It is more than LIFTED_M above where it rested."""
    over_destination: bool
    """It is within DESTINATION_M of its destination, horizontally."""


LIFTED_M = 0.04
"""An object this far (m) above its resting height is off the table."""

DESTINATION_M = 0.03
"""An object this close (m, horizontally) to where it goes is over its destination."""


def carried(
    data: mujoco.MjData,
    body: str,
    geoms: set[int],
    fingers: tuple[set[int], set[int]],
    rest_z: float,
    destination: ArrayLike,
    placed: bool,
) -> Carried:
    """`Carried` of `body` (its `geoms`), which rests with its centre at `rest_z` (m) and goes
    to `destination` (x, y)."""
    position = data.body(body).xpos
    offset = np.asarray(position[:2]) - np.asarray(destination)[:2]
    return Carried(
        placed=placed,
        held=gripped(data, geoms, fingers),
        lifted=bool(position[2] > rest_z + LIFTED_M),
        over_destination=bool(np.linalg.norm(offset) < DESTINATION_M),
    )


def resume_pick_and_place(index: int, objects: Sequence[Carried], strayed: bool) -> int:
    """The stage a pick-and-place plan (one `SEGMENT` of stages per object, objects in order)
    should be in, from the expert's stage `index` and what the world shows of each object.

    - Before placing an object that is already placed (the policy did it), go on to the next
      object not yet placed.
    - Lifting, transporting or placing an object the fingers do not hold (dropped, or never
      grasped): approach it again, wherever it lies now.
    - Approaching or adjusting to an object the fingers already hold: lift it.
    - With the tool `strayed` from the expert's path (another actor drove it there), work the
      actor did is read too: a held object already lifted is transported, one already over its
      destination is placed. (The expert's own lift and transport never trigger these.)
    """
    segment, offset = divmod(index, SEGMENT)
    here = objects[segment]
    if here.placed and offset < _PLACING:
        later = [s for s in range(segment + 1, len(objects)) if not objects[s].placed]
        return later[0] * SEGMENT if later else index
    if _LIFTING <= offset <= _PLACING and not here.held:
        return segment * SEGMENT
    if offset < _GRASPING and here.held:
        return segment * SEGMENT + _LIFTING
    if strayed and here.held and _LIFTING <= offset < _PLACING:
        if here.over_destination:
            return segment * SEGMENT + _PLACING
        if offset == _LIFTING and here.lifted:
            return segment * SEGMENT + _TRANSPORTING
    return index


def draw_hidden(rng: np.random.Generator, forced: int | None) -> int:
    """The episode's hidden variable: drawn from `rng` (always, so that forcing it keeps the
    rest of the random stream, hence the layout) unless `forced`."""
    drawn = int(rng.integers(2))
    return drawn if forced is None else int(forced)


def set_free_pose(
    model: mujoco.MjModel, data: mujoco.MjData, body: str, position: np.ndarray, yaw: float
) -> None:
    """Place a free-jointed body at `position` (m) with `yaw` (rad) about world z, at rest."""
    joint = model.body(body).jntadr[0]
    qadr, vadr = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
    data.qpos[qadr : qadr + 3] = position
    data.qpos[qadr + 3 : qadr + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    data.qvel[vadr : vadr + 6] = 0.0


def body_yaw(data: mujoco.MjData, body: str) -> float:
    """Yaw (rad) of a body's x axis about world z."""
    xmat = data.body(body).xmat.reshape(3, 3)
    return float(np.arctan2(xmat[1, 0], xmat[0, 0]))


def body_geoms(model: mujoco.MjModel, body: str) -> set[int]:
    """Ids of the geoms attached to `body`."""
    body_id = model.body(body).id
    return {g for g in range(model.ngeom) if model.geom_bodyid[g] == body_id}


def touching(data: mujoco.MjData, geoms_a: set[int], geoms_b: set[int]) -> bool:
    """Whether any geom of `geoms_a` is in contact with any geom of `geoms_b`."""
    for i in range(data.ncon):
        pair = (int(data.contact.geom1[i]), int(data.contact.geom2[i]))
        if (pair[0] in geoms_a and pair[1] in geoms_b) or (
            pair[1] in geoms_a and pair[0] in geoms_b
        ):
            return True
    return False


def finger_geoms(model: mujoco.MjModel) -> set[int]:
    """Ids of the finger geoms (what holds an object)."""
    left, right = finger_pair(model)
    return left | right


def finger_pair(model: mujoco.MjModel) -> tuple[set[int], set[int]]:
    """Ids of the left finger's geoms and of the right finger's."""
    return body_geoms(model, "finger_left"), body_geoms(model, "finger_right")


def gripped(data: mujoco.MjData, geoms: set[int], fingers: tuple[set[int], set[int]]) -> bool:
    """Whether both fingers of `fingers` (`finger_pair`) touch one of `geoms`."""
    return all(touching(data, finger, geoms) for finger in fingers)


Box = tuple[ArrayLike, ArrayLike]
"""An axis-aligned box: its centre and half-extents (`in_box`)."""


def place(held: bool, position: ArrayLike, target: Box, other: Box) -> str:
    """Where an object at `position` is (`PLACES`): "held" if a finger touches it, else inside
    its destination `target`, inside the other object's destination `other`, or elsewhere."""
    if held:
        return "held"
    if in_box(position, *target):
        return "target"
    return "other_target" if in_box(position, *other) else "elsewhere"


def placed(places: dict[str, str]) -> dict[str, bool]:
    """Pick-and-place sub-task success from `Task.places`: the object lies in its destination
    with no finger on it."""
    return {subtask: where == "target" for subtask, where in places.items()}


def in_box(point: ArrayLike, center: ArrayLike, half: ArrayLike) -> bool:
    """Whether `point` lies inside the axis-aligned box `center ± half`."""
    return bool(np.all(np.abs(np.asarray(point) - np.asarray(center)) <= np.asarray(half)))


def open_box_xml(
    name: str, center: tuple[float, float], half: float, wall: float, rgba: str
) -> str:
    """A square open bin: floor and four walls of height `wall` (m) around `center` (x, y)."""
    t = 0.004
    x, y = center
    walls = [
        (0.0, half + t, half + t, t),
        (0.0, -half - t, half + t, t),
        (half + t, 0.0, t, half + t),
        (-half - t, 0.0, t, half + t),
    ]
    geoms = [f'<geom type="box" size="{half} {half} 0.002" pos="0 0 0.002" rgba="{rgba}"/>']
    geoms += [
        f'<geom type="box" size="{sx} {sy} {wall / 2}" pos="{dx} {dy} {wall / 2}" rgba="{rgba}"/>'
        for dx, dy, sx, sy in walls
    ]
    return f'<body name="{name}" pos="{x} {y} 0">{"".join(geoms)}</body>'
