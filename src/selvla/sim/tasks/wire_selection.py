"""Wire selection (paper Task 2, visual + tactile): each wire into its bin, thin → rear, thick →
front.

Two wires of the same colour lie across a rack; their diameters differ by 0.4 mm as in the paper
(2.0 vs 2.4 mm). At 64×64 the external camera resolves ~4 mm per pixel and the wrist camera
~1.5 mm, so RGB cannot tell them apart, while the tactile imprint (a band as wide as the
diameter, ~0.19 mm per pixel) decides. The expert always takes the left wire first, then the
right one; its grasp height comes from the rack, not from the wire, so nothing in its motion
before the transport depends on which wire is thick.
"""

import mujoco
import numpy as np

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

WIRES = ("wire_left", "wire_right")
RADIUS_THIN, RADIUS_THICK = 0.0010, 0.0012
HALF_LENGTH = 0.075
"""A 15 cm cut of wire: wherever it lies (±1 cm), it rests at least 15 mm on each rail, and it
lies flat in a 16 cm bin."""
WIRE_DENSITY = 4000.0
"""kg/m³ of an insulated copper wire (a copper core in PVC): 1.9 and 2.7 g for the thin and the
thick 15 cm wire. MuJoCo's soft contact yields in proportion to the lighter body's mass, and so
does the tactile band that tells the wires apart (8 against 9 rows): the wire weighs what the
earlier 12 cm wire at 5000 did, whose band the tactile probe was measured on (at 5000 the 15 cm
thick wire pressed a thin one's 8 rows on 3 layouts of 50000.., width AUC 0.67 against 1.0). As
light as a plastic rod (1500), the wire sank up to 0.96 mm (p95 0.58) into a shaky grip (σ 0.05)
and squeezed out of the jaw on 3 of 40 lifts; at this mass, up to 0.47 mm (p95 0.38)."""

RAIL_TOP = 0.03
RAIL_GAP = 0.06
"""Rails at ±6 cm of the rack centre; the gripper takes the wire between them. The 22 mm pads
then clear a rail with the grasp 29-49 mm along the wire from its centre (the wire lies ±1 cm
off the rack centre), a margin like a real rack's. With rails at ±4 cm (9-29 mm), a pad landed
on a rail in every missed grasp of the policies on validation seeds (300000..300049: 9-59 mm
along the wire, the tool stopped 14-16 mm above it), and the expert's grasp moved 10 mm along the
wire failed on up to 45 % of layouts."""

RAIL_HALF_WIDTH = 0.01
"""Half the width (m) of a steel rail, measured along the wire."""

WIRE_OFFSET = 0.01
"""A wire's centre lies up to this far (m) from the rack centre, along the wire."""

INSULATION_FRICTION, RAIL_FRICTION = 0.4, 0.4
"""Sliding friction of the wire's PVC insulation and of the rack's smooth steel rails (PVC on
steel: ~0.3-0.5). MuJoCo takes the larger coefficient of a pair, so the rubber finger pads
(1.6) still grip the wire, while the wire slides along the rails. With both at 1.2-1.4 the wire
stuck to the rails: a jaw closing off-centre by a centimetre (a shaky arm) pushed one
force-limited finger open instead of sliding the wire into the other, and the grasp missed (4 of
40 picks under iid noise σ 0.05, 16 mm RMS at the tool); a real closing gripper centres a light
wire on its support."""

FRONT_BIN = np.array([0.26, -0.30])
REAR_BIN = np.array([0.46, -0.30])
BIN_HALF = 0.08
BIN_WALL = 0.04

SPEC = TaskSpec(
    name="wire_selection",
    prompt="Sort the wires by thickness: put the thin wire in the rear bin and the thick wire "
    "in the front bin.",
    phases=PICK_AND_PLACE_PHASES * 2,
    oracle=(
        ("approaching", ("external",)),
        ("adjusting", ("external",)),
        ("grasping", ("tactile",)),
        ("lifting", ("tactile",)),
        # The thickness decides which bin the wire goes to (results/decision_map.json).
        ("transporting", ("external", "tactile")),
        ("placing", ("external",)),
        ("releasing", ("external",)),
    ),
    subtasks=("left_wire_in_its_bin", "right_wire_in_its_bin"),
    max_steps=300,
    probe_phase="lifting",
    deciding_view="tactile",
    hidden="whether the left wire (picked first) is the thick one",
)


def _wire_xml(name: str, radius: float) -> str:
    h = HALF_LENGTH
    tip = 0.0008
    return f"""
    <body name="{name}" pos="0.4 0 0.05">
      <freejoint/>
      <geom type="capsule" fromto="{-h} 0 0 {h} 0 0" size="{radius}" rgba="0.85 0.35 0.08 1"
            density="{WIRE_DENSITY}" friction="{INSULATION_FRICTION} 0.02 0.0005" condim="6"/>
      <geom type="capsule" fromto="{h} 0 0 {h + 0.006} 0 0" size="{tip}" rgba="0.8 0.5 0.2 1"
            contype="0" conaffinity="0" mass="0.0002"/>
      <geom type="capsule" fromto="{-h} 0 0 {-h - 0.006} 0 0" size="{tip}"
            rgba="0.8 0.5 0.2 1" contype="0" conaffinity="0" mass="0.0002"/>
    </body>"""


def _rack_xml() -> str:
    rails = "".join(
        f'<geom type="box" size="{RAIL_HALF_WIDTH} 0.17 {RAIL_TOP / 2}" '
        f'pos="{dx} 0 {RAIL_TOP / 2}" '
        f'rgba="0.35 0.4 0.45 1" friction="{RAIL_FRICTION} 0.02 0.0005"/>'
        for dx in (-RAIL_GAP, RAIL_GAP)
    )
    return f'<body name="rack" pos="0.43 0 0">{rails}</body>'


class WireSelection(Task):
    spec = SPEC

    def objects_xml(self) -> str:
        # Which body is thick is decided per episode by swapping sizes, so both wire bodies
        # exist with both radii: the left/right bodies carry the radius of their episode.
        return (
            _wire_xml(WIRES[0], RADIUS_THIN)
            + _wire_xml(WIRES[1], RADIUS_THIN)
            + _rack_xml()
            + open_box_xml("front_bin", tuple(FRONT_BIN), BIN_HALF, BIN_WALL, "0.2 0.45 0.25 1")
            + open_box_xml("rear_bin", tuple(REAR_BIN), BIN_HALF, BIN_WALL, "0.2 0.3 0.5 1")
        )

    def bind(self, model: mujoco.MjModel) -> None:
        self._wire_geoms = {name: body_geoms(model, name) for name in WIRES}
        # The collision capsule of each wire is its first geom.
        self._capsule = {name: min(self._wire_geoms[name]) for name in WIRES}
        self._fingers = finger_geoms(model)
        self._finger_pair = finger_pair(model)

    def initialize_episode(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        rng: np.random.Generator,
        hidden: int | None = None,
    ) -> None:
        rack_x = rng.uniform(0.40, 0.46)
        model.body("rack").pos[:] = [rack_x, 0.0, 0.0]
        self.hidden_value = draw_hidden(rng, hidden)
        self.thick = WIRES[0] if self.hidden_value else WIRES[1]
        for name, side in zip(WIRES, (1.0, -1.0), strict=True):
            radius = RADIUS_THICK if name == self.thick else RADIUS_THIN
            geom = self._capsule[name]
            model.geom_size[geom, 0] = radius
            model.geom_rbound[geom] = HALF_LENGTH + radius
            model.geom_aabb[geom, 3:] = [radius, radius, HALF_LENGTH + radius]
            x = rack_x + rng.uniform(-WIRE_OFFSET, WIRE_OFFSET)
            y = side * rng.uniform(0.05, 0.10)
            position = np.array([x, y, RAIL_TOP + radius])
            set_free_pose(model, data, name, position, rng.uniform(-0.15, 0.15))

    def _bin_of(self, name: str) -> np.ndarray:
        return FRONT_BIN if name == self.thick else REAR_BIN

    def _bin_box(self, name: str) -> Box:
        """The inside of the bin wire `name` belongs in."""
        return [*self._bin_of(name), BIN_WALL / 2], [BIN_HALF, BIN_HALF, BIN_WALL / 2]

    def gripping(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Whether both fingers touch a wire."""
        return self.held_wire(data) is not None

    def held_wire(self, data: mujoco.MjData) -> str | None:
        """The wire both fingers touch (of `WIRES`), or None."""
        pair = self._finger_pair
        return next((n for n, g in self._wire_geoms.items() if gripped(data, g, pair)), None)

    def subtask_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, bool]:
        return placed(self.places(model, data))

    def places(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, str]:
        """Each wire's sub-task → its bin, the other wire's bin, held or elsewhere."""
        return {
            subtask: place(
                touching(data, self._wire_geoms[name], self._fingers),
                data.body(name).xpos,
                self._bin_box(name),
                self._bin_box(other),
            )
            for name, other, subtask in zip(WIRES, WIRES[::-1], self.spec.subtasks, strict=True)
        }

    def resume(self, model: mujoco.MjModel, data: mujoco.MjData, index: int, strayed: bool) -> int:
        success = self.subtask_success(model, data)
        objects = [
            carried(
                data,
                name,
                self._wire_geoms[name],
                self._finger_pair,
                RAIL_TOP + RADIUS_THICK,
                self._bin_of(name),
                success[subtask],
            )
            for name, subtask in zip(WIRES, self.spec.subtasks, strict=True)
        ]
        return resume_pick_and_place(index, objects, strayed)

    def plan(self) -> list[Stage]:
        stages: list[Stage] = []
        # Mid-height of a wire of the mean radius: the grasp height must not encode the size.
        grasp_z = RAIL_TOP + 0.5 * (RADIUS_THIN + RADIUS_THICK)
        for name in WIRES:  # fixed spatial order: left, then right

            def above(model, data, name=name, z=0.12):
                return [*data.body(name).xpos[:2], z], body_yaw(data, name)

            def grasp(model, data, name=name):
                return [*data.body(name).xpos[:2], grasp_z], body_yaw(data, name)

            def destination(model, data, name=name, z=0.12):
                return [*self._bin_of(name), z], 0.0

            def drop(model, data, name=name):
                return [*self._bin_of(name), 0.035], 0.0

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
