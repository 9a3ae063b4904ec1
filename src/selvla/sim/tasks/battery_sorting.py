"""Battery sorting (paper Task 1, visual + thermal): the hot battery to the discard bin, the
normal one onto the conveyor.

Two identical-looking batteries lie side by side; one, chosen at random, is hot. The expert
always picks the left battery first, then the right one, so its motion up to the first lift is
the same whatever the hidden variable; only the thermal camera shows which battery is hot.
"""

import mujoco
import numpy as np

from selvla.sim.robot import TCP_SITE
from selvla.sim.tasks.base import (
    PICK_AND_PLACE_PHASES,
    Box,
    Stage,
    Task,
    TaskSpec,
    body_geoms,
    body_yaw,
    carried,
    draw_hidden,
    finger_geoms,
    finger_pair,
    gripped,
    open_box_xml,
    place,
    placed,
    resume_pick_and_place,
    set_free_pose,
    touching,
)

HOT_C = 62.0
BATTERIES = ("battery_left", "battery_right")
HALF = (0.032, 0.013, 0.013)
"""Battery half sizes (m): a 64 mm cell lying on its side."""

GRASP_Z = 0.018
"""Tool height when grasping: the pads reach 3 mm above the table."""

CONVEYOR = np.array([0.36, -0.33])
CONVEYOR_HALF = np.array([0.2, 0.065])
CONVEYOR_TOP = 0.04
BIN = np.array([0.36, 0.33])
BIN_HALF = 0.075
BIN_WALL = 0.05
ON_CONVEYOR: Box = ([*CONVEYOR, CONVEYOR_TOP + HALF[2] + 0.01], [*CONVEYOR_HALF, 0.012])
"""Where a battery's centre lies when it rests on the belt (the normal battery's sub-task)."""
IN_BIN: Box = ([*BIN, BIN_WALL / 2], [BIN_HALF, BIN_HALF, BIN_WALL / 2])
"""Where a battery's centre lies inside the bin (the hot battery's sub-task)."""

SPEC = TaskSpec(
    name="battery_sorting",
    prompt="Put the normal battery on the conveyor and discard the overheated battery in the bin.",
    phases=PICK_AND_PLACE_PHASES * 2,
    oracle=(
        ("approaching", ("thermal",)),
        ("adjusting", ("thermal",)),
        ("grasping", ("external",)),
        ("lifting", ("external",)),
        # The heat decides where the battery is carried (results/decision_map.json).
        ("transporting", ("external", "thermal")),
        ("placing", ("external",)),
        ("releasing", ("external",)),
    ),
    subtasks=("normal_battery_on_conveyor", "hot_battery_in_bin"),
    max_steps=300,
    probe_phase="approaching",
    deciding_view="thermal",
    hidden="whether the left battery (picked first) is the hot one",
)


def _battery_xml(name: str) -> str:
    hx, hy, hz = HALF
    return f"""
    <body name="{name}" pos="0.4 0 {hz}">
      <freejoint/>
      <geom type="box" size="{hx} {hy} {hz}" rgba="0.15 0.35 0.75 1" mass="0.045"
            friction="1.2 0.02 0.0005"/>
      <geom type="box" size="0.004 {hy * 0.7} {hz * 0.7}" pos="{hx + 0.003} 0 0"
            rgba="0.75 0.75 0.78 1" contype="0" conaffinity="0" mass="0.001"/>
      <geom type="box" size="0.003 {hy + 0.0005} {hz + 0.0005}" pos="{-hx + 0.006} 0 0"
            rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0" mass="0.001"/>
    </body>"""


def _conveyor_xml() -> str:
    (x, y), (hx, hy) = CONVEYOR, CONVEYOR_HALF
    top = CONVEYOR_TOP
    stripes = "".join(
        f'<geom type="box" size="0.004 {hy} 0.0005" pos="{dx:.3f} 0 {top / 2 + 0.0002}" '
        f'rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>'
        for dx in np.linspace(-hx + 0.02, hx - 0.02, 9)
    )
    return f"""
    <body name="conveyor" pos="{x} {y} {top / 2}">
      <geom name="belt" type="box" size="{hx} {hy} {top / 2}" rgba="0.18 0.18 0.2 1"
            friction="1.0 0.02 0.0005"/>
      <geom type="cylinder" size="{top / 2 + 0.002} {hy + 0.005}" pos="{hx} 0 0"
            quat="0.7071 0.7071 0 0" rgba="0.6 0.6 0.62 1"/>
      <geom type="cylinder" size="{top / 2 + 0.002} {hy + 0.005}" pos="{-hx} 0 0"
            quat="0.7071 0.7071 0 0" rgba="0.6 0.6 0.62 1"/>
      {stripes}
    </body>"""


class BatterySorting(Task):
    spec = SPEC

    def objects_xml(self) -> str:
        return (
            "".join(_battery_xml(name) for name in BATTERIES)
            + _conveyor_xml()
            + open_box_xml(
                "bin", (float(BIN[0]), float(BIN[1])), BIN_HALF, BIN_WALL, "0.75 0.55 0.1 1"
            )
        )

    def bind(self, model: mujoco.MjModel) -> None:
        self._battery_geoms = {name: body_geoms(model, name) for name in BATTERIES}
        self._fingers = finger_geoms(model)
        self._finger_pair = finger_pair(model)

    def initialize_episode(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        rng: np.random.Generator,
        hidden: int | None = None,
    ) -> None:
        center_x = rng.uniform(0.40, 0.47)
        for name, side in zip(BATTERIES, (1.0, -1.0), strict=True):
            x = center_x + rng.uniform(-0.025, 0.025)
            y = side * rng.uniform(0.06, 0.11)
            set_free_pose(model, data, name, np.array([x, y, HALF[2]]), rng.uniform(-0.35, 0.35))
        self.hidden_value = draw_hidden(rng, hidden)
        self.hot = BATTERIES[0] if self.hidden_value else BATTERIES[1]
        self.normal = BATTERIES[1] if self.hidden_value else BATTERIES[0]

    def geom_temperature(self, model: mujoco.MjModel) -> np.ndarray:
        temperature = super().geom_temperature(model)
        temperature[list(self._battery_geoms[self.hot])] = HOT_C
        return temperature

    def _resting(self, data: mujoco.MjData, name: str) -> bool:
        return not touching(data, self._battery_geoms[name], self._fingers)

    def gripping(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Whether both fingers touch a battery."""
        return any(
            gripped(data, geoms, self._finger_pair) for geoms in self._battery_geoms.values()
        )

    def privileged_signal(self, model: mujoco.MjModel, data: mujoco.MjData) -> int:
        """Whether the battery nearest the tool centre is the hot one: what a thermal camera
        shows of the battery in hand or about to be grasped, first pick or second. (The
        episode's bit, whether the left battery is hot, would leave the policy to remember
        which pick it is on.)"""
        tcp = data.site(TCP_SITE).xpos
        nearest = min(BATTERIES, key=lambda name: float(np.linalg.norm(data.body(name).xpos - tcp)))
        return int(nearest == self.hot)

    def subtask_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, bool]:
        return placed(self.places(model, data))

    def places(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, str]:
        """The normal battery's sub-task → the conveyor, the bin, held or elsewhere; the hot
        one's → the bin, the conveyor, held or elsewhere."""
        return {
            subtask: place(not self._resting(data, name), data.body(name).xpos, target, other)
            for subtask, name, target, other in (
                ("normal_battery_on_conveyor", self.normal, ON_CONVEYOR, IN_BIN),
                ("hot_battery_in_bin", self.hot, IN_BIN, ON_CONVEYOR),
            )
        }

    def resume(self, model: mujoco.MjModel, data: mujoco.MjData, index: int, strayed: bool) -> int:
        success = self.subtask_success(model, data)
        subtask = {self.normal: "normal_battery_on_conveyor", self.hot: "hot_battery_in_bin"}
        objects = [
            carried(
                data,
                name,
                self._battery_geoms[name],
                self._finger_pair,
                HALF[2],
                CONVEYOR if name == self.normal else BIN,
                success[subtask[name]],
            )
            for name in BATTERIES
        ]
        return resume_pick_and_place(index, objects, strayed)

    def plan(self) -> list[Stage]:
        stages: list[Stage] = []
        for name in BATTERIES:  # fixed spatial order: left, then right

            def above(model, data, name=name, z=0.12):
                return [*data.body(name).xpos[:2].tolist(), z], body_yaw(data, name)

            def grasp(model, data, name=name):
                return [*data.body(name).xpos[:2].tolist(), GRASP_Z], body_yaw(data, name)

            def destination(model, data, name=name, z=0.14):
                target = CONVEYOR if name == self.normal else BIN
                return [*target, z], 0.0

            def drop(model, data, name=name):
                # Release 5 mm above the belt or the bin floor.
                lift = HALF[2] + 0.005 + (GRASP_Z - HALF[2])
                if name == self.normal:
                    return [*CONVEYOR, CONVEYOR_TOP + lift], 0.0
                return [*BIN, 0.004 + lift], 0.0

            stages += [
                Stage("approaching", above, 0.0, clearance=0.12),
                Stage("adjusting", grasp, 0.0),
                Stage("grasping", None, 1.0, steps=10),
                Stage("lifting", above, 1.0),
                Stage("transporting", destination, 1.0),
                Stage("placing", drop, 1.0),
                Stage("releasing", None, 0.0, steps=8),
            ]
        return stages
