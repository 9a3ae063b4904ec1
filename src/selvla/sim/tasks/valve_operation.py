"""Valve operation (paper Task 3, visual + thermal + tactile): rotate the valve on the hot side
open and hold down the front button.

Two hoses run into two identical valves; one hose, at random, is hot. The expert first moves to
an inspection pose centred between the valves (the same whatever side is hot), so the thermal
camera decides during `approaching`; only then does it go to the hot side, grip the lever
(tactile) and turn it open (the tool turns 18 % past a quarter turn, since the lever slips in the
grip), and finally press and hold the button in front.

Success asks for deliberate work: a valve counts as opened only if it was open and had been turned
most of the way while the gripper held its lever (a knocked lever swings open too), and the
other valve counts as left closed only once the hot one is opened and the button is held.
Opening the valve and holding the button are events (latched when they happen); the other valve
left closed is an outcome, read at the end.
"""

import math

import mujoco
import numpy as np

from selvla.core.constants import FPS
from selvla.sim.tasks.base import (
    Stage,
    Task,
    TaskSpec,
    body_geoms,
    body_yaw,
    draw_hidden,
    finger_pair,
    gripped,
    touching,
)

VALVES = ("valve_left", "valve_right")
HOT_HOSE_C, HOT_FITTING_C = 68.0, 48.0
FITTING_TOP = 0.06
LEVER_Z = 0.085
OPEN_ANGLE = 0.5 * math.pi
"""A quarter turn: the lever across the hose, fully open."""
OPEN_ENOUGH, CLOSED_ENOUGH = 1.2, 0.3
"""A valve counts as open past 1.2 rad (69°) and as closed below 0.3 rad (17°)."""

EXPERT_TURN = 1.18 * OPEN_ANGLE
"""Tool yaw (rad, 1.85) the expert turns while gripping the lever. The lever slips ~0.35 rad in
the force-limited grip, so a quarter turn of the tool left it at 1.23 rad, 2 % past OPEN_ENOUGH
(a turn 5 % short failed every time); this one leaves it at ~1.47 rad, 22 % past it and still
short of the hinge's stop (1.75 rad)."""

TURNED_IN_GRIP = 1.0
"""Rotation (rad) of a lever that must happen in the grip (GRIP_HOLD_STEPS) for the valve to
count as deliberately opened. A free lever turns under any touch: an arm sweeping through it
knocks it open, and untrained policies did so on most episodes of a 30-step REDUCED study."""

GRIP_HOLD_STEPS = 5
"""Control steps (1/3 s) a grip lasts without both fingers touching the lever, as long as one
still does. A force-limited finger cannot follow a shaky arm within a step, so both fingers on
the lever flicker on and off through a turn that the grip does make (iid noise σ 0.05, 13 mm
RMS at the tool, left half the steps of the turn without both, and a median 0.90 rad of credit
for a 1.5 rad turn when each step's end had to show both); a real grasp detector is debounced
the same way. The grip starts only when both fingers touch (a single finger pushing the lever
earns nothing, and random actions never put both on it), and ends once neither does or after
this many steps. A step's rotation is made in the grip if the grip held at the step's start or
at its end."""

BUTTON_TOP = 0.042
BUTTON_TRAVEL = 0.01
PRESSED_DEPTH = 0.006
EXPERT_PRESS = 0.014
"""How far (m) below the cap's top the expert aims the pads' lower edge: 4 mm past the cap's
10 mm travel (it aimed 9 mm, and reached 9.6), so that the cap bottoms out even with the tool a few
millimetres high. Pushed by the arm's position servo, the soft travel limit yields to ~11.8 mm."""
HOLD_STEPS = 20
"""Control steps (1.3 s) the button must stay pressed to count as held."""

_ADJUSTING, _GRASPING, _ROTATING, _RELEASING, _LIFTING, _TRANSPORTING = range(1, 7)
"""Indices of those stages in `ValveOperation.plan()`."""

SPEC = TaskSpec(
    name="valve_operation",
    prompt="Rotate the valve on the hot side and hold down the front button.",
    phases=(
        "approaching",
        "adjusting",
        "grasping",
        "rotating",
        "releasing",
        "lifting",
        "transporting",
        "pressing",
    ),
    oracle=(
        ("approaching", ("thermal",)),
        ("adjusting", ("thermal",)),
        ("grasping", ("tactile",)),
        ("rotating", ("tactile",)),
        ("releasing", ("tactile",)),
        ("lifting", ("external",)),
        ("transporting", ("external",)),
        ("pressing", ("external", "tactile")),
    ),
    subtasks=("hot_valve_open", "other_valve_closed", "button_held"),
    max_steps=250,
    probe_phase="approaching",
    deciding_view="thermal",
    hidden="whether the left hose is the hot one",
    events=("hot_valve_open", "button_held"),
)


# Moving parts mounted on static bodies collide with the robot only (see robot.default_xml):
# MuJoCo does not filter contacts between a static body and its child, and a lever rubbing on
# its own fitting would jam.
_ROBOT_ONLY = 'contype="4" conaffinity="2"'


def _valve_xml(name: str) -> str:
    grey = 'rgba="0.55 0.57 0.6 1"'
    return f"""
    <body name="{name}" pos="0.47 0 0">
      <geom name="{name}_fitting" type="cylinder" size="0.02 {FITTING_TOP / 2}"
            pos="0 0 {FITTING_TOP / 2}" {grey}/>
      <geom name="{name}_hose" type="capsule" fromto="0.025 0 0.012 0.26 0 0.012" size="0.011"
            rgba="0.08 0.08 0.09 1"/>
      <geom type="cylinder" size="0.013 0.008" pos="0.022 0 0.012" quat="0.7071 0 0.7071 0"
            {grey}/>
      <body name="{name}_lever" pos="0 0 {FITTING_TOP}">
        <joint name="{name}_hinge" type="hinge" axis="0 0 1" range="-0.1 1.75" damping="0.05"
               frictionloss="0.04" armature="0.002"/>
        <geom type="cylinder" size="0.008 0.011" pos="0 0 0.011" {grey} mass="0.03"
              {_ROBOT_ONLY}/>
        <geom type="box" size="0.04 0.006 0.006" pos="0.012 0 {LEVER_Z - FITTING_TOP}"
              rgba="0.8 0.1 0.1 1" mass="0.03" friction="1.5 0.02 0.0005" {_ROBOT_ONLY}/>
      </body>
    </body>"""


def _button_xml() -> str:
    return f"""
    <body name="button" pos="0.3 0 0">
      <geom type="box" size="0.028 0.028 0.015" pos="0 0 0.015" rgba="0.9 0.8 0.15 1"/>
      <body name="button_cap" pos="0 0 {BUTTON_TOP - 0.006}">
        <joint name="button_slide" type="slide" axis="0 0 1" range="-{BUTTON_TRAVEL} 0"
               stiffness="300" springref="0.002" damping="3"/>
        <geom type="cylinder" size="0.016 0.006" rgba="0.85 0.05 0.05 1" mass="0.02"
              {_ROBOT_ONLY}/>
      </body>
    </body>"""


class ValveOperation(Task):
    spec = SPEC

    def objects_xml(self) -> str:
        return "".join(_valve_xml(name) for name in VALVES) + _button_xml()

    def bind(self, model: mujoco.MjModel) -> None:
        self._hinge = {name: model.joint(f"{name}_hinge").qposadr[0] for name in VALVES}
        self._slide = model.joint("button_slide").qposadr[0]
        self._hose = {name: model.geom(f"{name}_hose").id for name in VALVES}
        self._fitting = {name: model.geom(f"{name}_fitting").id for name in VALVES}
        self._lever_geoms = {name: body_geoms(model, f"{name}_lever") for name in VALVES}
        self._fingers = finger_pair(model)

    def initialize_episode(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        rng: np.random.Generator,
        hidden: int | None = None,
    ) -> None:
        x = rng.uniform(0.44, 0.50)
        for name, side in zip(VALVES, (1.0, -1.0), strict=True):
            y = side * rng.uniform(0.09, 0.12)
            yaw = rng.uniform(-0.15, 0.15)
            model.body(name).pos[:] = [x + rng.uniform(-0.01, 0.01), y, 0.0]
            model.body(name).quat[:] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        model.body("button").pos[:] = [rng.uniform(0.27, 0.32), rng.uniform(-0.03, 0.03), 0.0]
        self.hidden_value = draw_hidden(rng, hidden)
        self.hot = VALVES[0] if self.hidden_value else VALVES[1]
        self.other = VALVES[1] if self.hidden_value else VALVES[0]
        self.held_steps = 0
        # Levers start at 0 rad (mj_resetData); the settle steps do not touch them.
        self._angle = dict.fromkeys(VALVES, 0.0)
        self._steps_since_both = dict.fromkeys(VALVES, GRIP_HOLD_STEPS)
        self._held_before = dict.fromkeys(VALVES, False)
        self.turned_in_grip = dict.fromkeys(VALVES, 0.0)

    def geom_temperature(self, model: mujoco.MjModel) -> np.ndarray:
        temperature = super().geom_temperature(model)
        temperature[self._hose[self.hot]] = HOT_HOSE_C
        temperature[self._fitting[self.hot]] = HOT_FITTING_C
        return temperature

    def _pressed(self, data: mujoco.MjData) -> bool:
        return bool(data.qpos[self._slide] <= -PRESSED_DEPTH)

    def _fingers_on(self, data: mujoco.MjData, name: str) -> tuple[bool, bool]:
        """Whether the left and the right finger touch the lever of valve `name`."""
        lever = self._lever_geoms[name]
        left, right = self._fingers
        return touching(data, left, lever), touching(data, right, lever)

    def _update_grip(self, data: mujoco.MjData, name: str) -> bool:
        """Advance the grip on the lever of valve `name` by one step; whether it holds now
        (GRIP_HOLD_STEPS): both fingers touch it, or one does and both did within the last
        GRIP_HOLD_STEPS steps."""
        left, right = self._fingers_on(data, name)
        since = 0 if left and right else self._steps_since_both[name] + 1
        self._steps_since_both[name] = min(since, GRIP_HOLD_STEPS)
        return (left or right) and since < GRIP_HOLD_STEPS

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.held_steps = self.held_steps + 1 if self._pressed(data) else 0
        for name in VALVES:
            angle = float(data.qpos[self._hinge[name]])
            held = self._update_grip(data, name)
            # In the grip at the step's start or end; signed: turning back undoes the credit.
            if held or self._held_before[name]:
                self.turned_in_grip[name] += angle - self._angle[name]
            self._angle[name], self._held_before[name] = angle, held

    def _opened(self, data: mujoco.MjData, name: str) -> bool:
        """Open now, and turned open deliberately: most of the turn made with the lever gripped."""
        return bool(
            data.qpos[self._hinge[name]] >= OPEN_ENOUGH
            and self.turned_in_grip[name] >= TURNED_IN_GRIP
        )

    def progress(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """The hot valve's angle (open at OPEN_ENOUGH) and how much of it turned in the grip
        (TURNED_IN_GRIP), the button's depth (PRESSED_DEPTH) and how long it has stayed
        pressed (HOLD_STEPS)."""
        return {
            "hot_valve_rad": float(data.qpos[self._hinge[self.hot]]),
            "turned_in_grip_rad": float(self.turned_in_grip[self.hot]),
            "button_depth_mm": float(-1000 * data.qpos[self._slide]),
            "button_pressed_s": self.held_steps / FPS,
        }

    def gripping(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Whether both fingers touch a valve's lever."""
        return any(gripped(data, geoms, self._fingers) for geoms in self._lever_geoms.values())

    def subtask_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, bool]:
        held = self.held_steps >= HOLD_STEPS
        hot_open = self._opened(data, self.hot)
        return {
            "hot_valve_open": hot_open,
            # An outcome, but one that counts only once the operation is done (the hot valve
            # opened and the button held, now or earlier): closed at reset, or left closed by a
            # policy that never turns any valve, is no achievement.
            "other_valve_closed": (held or self.happened("button_held"))
            and (hot_open or self.happened("hot_valve_open"))
            and bool(data.qpos[self._hinge[self.other]] <= CLOSED_ENOUGH),
            "button_held": held,
        }

    def _lever(self, data: mujoco.MjData, name: str) -> tuple[list[float], float]:
        """Grasp point (hub axis, lever height) and the lever's yaw."""
        body = data.body(f"{name}_lever")
        xmat = body.xmat.reshape(3, 3)
        return [*body.xpos[:2], LEVER_Z], float(math.atan2(xmat[1, 0], xmat[0, 0]))

    def resume(self, model: mujoco.MjModel, data: mujoco.MjData, index: int, strayed: bool) -> int:
        """Once the hot valve is open (the policy may have turned it), the lever is let go: a
        stage before the turn, or the turn itself once the fingers are off the lever, goes on to
        releasing, or straight to the button when the tool has strayed from the lever (the
        policy let go and left; so do releasing and lifting then). Before the turn, a hot lever
        already gripped goes to the turn; during the turn, a grip lost before the valve opened
        goes back to adjusting onto the lever (as it lies now) to grasp again."""
        opened = self.happened("hot_valve_open") or self._opened(data, self.hot)
        held = gripped(data, self._lever_geoms[self.hot], self._fingers)
        if opened and index < _TRANSPORTING and (index < _ROTATING or not held):
            return _TRANSPORTING if strayed and not held else max(index, _RELEASING)
        if index < _GRASPING and held:
            return _ROTATING
        if index == _ROTATING and not opened and not self._held_before[self.hot]:
            return _ADJUSTING
        return index

    def plan(self) -> list[Stage]:
        def inspect(model, data):
            centre = 0.5 * (data.body(VALVES[0]).xpos + data.body(VALVES[1]).xpos)
            return [centre[0] - 0.03, centre[1], 0.22], 0.0

        def lever(model, data):
            return self._lever(data, self.hot)

        def above_lever(model, data):
            position, yaw = self._lever(data, self.hot)
            return [*position[:2], 0.15], yaw

        # Towards and onto the button the tool keeps its yaw (the round cap takes any): turning
        # back to yaw 0 after EXPERT_TURN, the nearest half turn is ±π, past j6's limit.
        def above_button(model, data):
            return [*data.body("button").xpos[:2], 0.12], body_yaw(data, "link6")

        def press(model, data):
            # The pads' lower edge sits 15 mm under the tcp.
            position = [*data.body("button").xpos[:2], BUTTON_TOP - EXPERT_PRESS + 0.015]
            return position, body_yaw(data, "link6")

        return [
            Stage("approaching", inspect, 0.0, steps=24),
            Stage("adjusting", lever, 0.0, clearance=0.15),
            Stage("grasping", None, 1.0, steps=10),
            Stage("rotating", lever, 1.0, steps=18, turn=EXPERT_TURN),
            Stage("releasing", None, 0.0, steps=6),
            Stage("lifting", above_lever, 0.0),
            Stage("transporting", above_button, 1.0),
            Stage(
                "pressing",
                press,
                1.0,
                until=lambda model, data: self.held_steps >= HOLD_STEPS,
            ),
        ]
