"""The 6-DoF arm with a parallel-jaw gripper, written in MJCF from primitive geoms.

Owns the robot's kinematics, actuators, the wrist camera and the tactile pad camera, and the map
between the 7-D action/state and the 8 actuators. Knows nothing of tasks, sensors' image
processing or Gymnasium.

Kinematics: base yaw, shoulder pitch, elbow pitch, forearm roll, wrist pitch, tool roll. The tool
frame's +z points out of the palm towards the finger tips; the fingers close along tool y. The
`tcp` site sits between the finger pads.
"""

import mujoco
import numpy as np

from selvla.core.constants import GRIPPER_THRESHOLD

ARM_JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")
FINGER_JOINTS = ("finger_left", "finger_right")
ARM_RANGES = np.array(
    [[-2.9, 2.9], [-2.0, 2.0], [-2.7, 2.7], [-2.9, 2.9], [-2.3, 2.3], [-3.1, 3.1]],
    dtype=np.float64,
)
"""Joint limits in rad; the env rejects target angles outside them."""

FINGER_OPEN = 0.04
"""Finger travel in m when the command is 0 (jaw opening 8 cm)."""

FINGER_SQUEEZE = -0.008
"""Target when the command is 1: past the closed stop, so the force-limited fingers squeeze any
object with the same force whatever its width (the commanded target never encodes a size)."""

TCP_SITE = "tcp"
WRIST_CAMERA = "wrist"
TACTILE_CAMERA = "tactile"
TACTILE_PAD_GROUP = 3
"""Geom group of the left finger; the tactile render hides it, so it sees through its own pad."""

TACTILE_BACKOFF = 0.005
"""Distance in m from the tactile camera to the rigid pad surface it looks through."""

TACTILE_GEL = 0.0016
"""Elastomer thickness in m. The left pad reports (inactive) contacts this far out, so the
tactile sensor knows without rendering when nothing is near its gel."""

TACTILE_FIELD = 0.012
"""Edge length in m of the square pad patch the tactile camera images (orthographic)."""

MOTOR_C = 31.0
"""Surface temperature of the arm's links in °C: warm motors make the arm visible to the
thermal camera."""

HOME_QPOS = np.array([0.0, 0.35, 1.75, 0.0, 1.05, 0.0])
"""A tool-down pose above the table, the posture the IK is pulled towards."""

_ARM_MATERIAL = 'rgba="0.86 0.87 0.9 1"'
_JOINT_MATERIAL = 'rgba="0.25 0.3 0.38 1"'
_FINGER = (
    'type="box" size="0.011 0.004 0.015" rgba="0.2 0.2 0.22 1" friction="1.6 0.02 0.0005" '
    'condim="4" solref="0.004 1" solimp="0.95 0.99 0.0005"'
)


def robot_xml() -> str:
    """The `<worldbody>` content of the arm, its base at the world origin on the table."""
    r = ARM_RANGES
    return f"""
    <body name="base" pos="0 0 0" childclass="robot">
      <geom type="cylinder" size="0.07 0.04" pos="0 0 0.04" {_JOINT_MATERIAL}/>
      <body name="link1" pos="0 0 0.08" gravcomp="1">
        <joint name="j1" axis="0 0 1" range="{r[0, 0]} {r[0, 1]}" damping="25" armature="0.1"/>
        <geom type="cylinder" size="0.05 0.05" pos="0 0 0.05" {_ARM_MATERIAL} mass="2"/>
        <body name="link2" pos="0 0 0.1" gravcomp="1">
          <joint name="j2" axis="0 1 0" range="{r[1, 0]} {r[1, 1]}" damping="30" armature="0.1"/>
          <geom type="cylinder" size="0.045 0.04" quat="0.7071 0.7071 0 0" {_JOINT_MATERIAL}
                mass="0.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.38" size="0.035" {_ARM_MATERIAL} mass="1.5"/>
          <body name="link3" pos="0 0 0.38" gravcomp="1">
            <joint name="j3" axis="0 1 0" range="{r[2, 0]} {r[2, 1]}" damping="22"
                   armature="0.08"/>
            <geom type="cylinder" size="0.038 0.035" quat="0.7071 0.7071 0 0" {_JOINT_MATERIAL}
                  mass="0.4"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.32" size="0.03" {_ARM_MATERIAL}
                  mass="1"/>
            <body name="link4" pos="0 0 0.32" gravcomp="1">
              <joint name="j4" axis="0 0 1" range="{r[3, 0]} {r[3, 1]}" damping="8"
                     armature="0.05"/>
              <geom type="cylinder" size="0.03 0.015" {_JOINT_MATERIAL} mass="0.3"/>
              <body name="link5" pos="0 0 0.03" gravcomp="1">
                <joint name="j5" axis="0 1 0" range="{r[4, 0]} {r[4, 1]}" damping="8"
                       armature="0.05"/>
                <geom type="cylinder" size="0.03 0.03" quat="0.7071 0.7071 0 0"
                      {_JOINT_MATERIAL} mass="0.3"/>
                <geom type="capsule" fromto="0 0 0 0 0 0.05" size="0.027" {_ARM_MATERIAL}
                      mass="0.3"/>
                <body name="link6" pos="0 0 0.06" gravcomp="1">
                  <joint name="j6" axis="0 0 1" range="{r[5, 0]} {r[5, 1]}" damping="4"
                         armature="0.03"/>
                  <geom type="cylinder" size="0.032 0.01" {_JOINT_MATERIAL} mass="0.2"/>
                  <geom name="palm" type="box" size="0.02 0.055 0.015" pos="0 0 0.025"
                        {_ARM_MATERIAL} mass="0.3"/>
                  <camera name="{WRIST_CAMERA}" pos="-0.075 0 0.0" xyaxes="0 1 0 0.866 0 -0.5"
                          fovy="70"/>
                  <geom type="box" size="0.01 0.012 0.02" pos="-0.088 0 -0.005"
                        {_JOINT_MATERIAL} mass="0.05" contype="0" conaffinity="0"/>
                  <site name="{TCP_SITE}" pos="0 0 0.1" size="0.004" rgba="1 0 0 0" group="4"/>
                  <body name="finger_left" pos="0 0 0.078" gravcomp="1">
                    <joint name="finger_left" type="slide" axis="0 1 0" range="0 {FINGER_OPEN}"
                           damping="15" armature="0.02"/>
                    <geom name="pad_left" pos="0 0.004 0.022" {_FINGER} group="{TACTILE_PAD_GROUP}"
                          mass="0.05" margin="{TACTILE_GEL}" gap="{TACTILE_GEL}"/>
                    <geom type="box" size="0.011 0.006 0.02" pos="0 0.014 -0.01"
                          rgba="0.3 0.3 0.33 1" group="{TACTILE_PAD_GROUP}" mass="0.03"
                          contype="0" conaffinity="0"/>
                    <camera name="{TACTILE_CAMERA}" pos="0 {TACTILE_BACKOFF} 0.022"
                            xyaxes="1 0 0 0 0 -1" projection="orthographic" fovy="{TACTILE_FIELD}"/>
                  </body>
                  <body name="finger_right" pos="0 0 0.078" gravcomp="1">
                    <joint name="finger_right" type="slide" axis="0 -1 0"
                           range="0 {FINGER_OPEN}" damping="15" armature="0.02"/>
                    <geom name="pad_right" pos="0 -0.004 0.022" {_FINGER} mass="0.05"/>
                    <geom type="box" size="0.011 0.006 0.02" pos="0 -0.014 -0.01"
                          rgba="0.3 0.3 0.33 1" mass="0.03" contype="0" conaffinity="0"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    """


def default_xml() -> str:
    """Defaults of the robot's geoms: they collide with the world but not with each other
    (contype 2 & conaffinity 1 = 0), so the arm never jams on itself. A part with contype 4 and
    conaffinity 2 touches the robot (2 & 2) and nothing else."""
    return '<default class="robot"><geom contype="2" conaffinity="1"/></default>'


def actuator_xml() -> str:
    """Position actuators: 6 arm joints, then the two fingers (force-limited)."""
    gains = (300, 400, 300, 120, 120, 60)
    arm = "\n".join(
        f'<position name="a_{j}" joint="{j}" kp="{kp}" ctrlrange="{lo} {hi}"/>'
        for j, kp, (lo, hi) in zip(ARM_JOINTS, gains, ARM_RANGES, strict=True)
    )
    fingers = "\n".join(
        f'<position name="a_{j}" joint="{j}" kp="400" forcerange="-2 2" '
        f'ctrlrange="{FINGER_SQUEEZE} {FINGER_OPEN}"/>'
        for j in FINGER_JOINTS
    )
    return f"<actuator>{arm}\n{fingers}</actuator>"


def robot_geoms(model) -> list[int]:
    """Ids of every geom of the robot (bodies under `base`)."""
    base = model.body("base").id
    bodies = {b for b in range(model.nbody) if _descends(model, b, base)}
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies]


def _descends(model, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = model.body_parentid[body]
    return False


def binary_gripper(command: float) -> float:
    """The gripper's binary state, 1.0 (closed) or 0.0 (open), for a command in [0, 1].

    The gripper is binary as a real parallel gripper's open/close signal is: a closed command
    squeezes at full force whatever its value (a continuous command set the grip force, and a
    policy's 0.75 dropped the wire every time), and the state reports this binary value, so a
    demonstration and a closed-loop rollout mean the same by it."""
    return 1.0 if float(command) >= GRIPPER_THRESHOLD else 0.0


def gripper_target(closed: float) -> float:
    """Finger actuator target (m) for the binary gripper state (`binary_gripper`: 0 = open,
    1 = closed)."""
    return FINGER_SQUEEZE if closed else FINGER_OPEN


def commanded_closed(data: mujoco.MjData) -> bool:
    """Whether the gripper is commanded closed now (its finger actuators' target)."""
    return bool(data.ctrl[6] == gripper_target(1.0))


def standalone_xml() -> str:
    """The robot alone, for inverse kinematics: same kinematics as in the work cell."""
    return f"""
    <mujoco model="selvla_arm">
      <compiler angle="radian"/>
      <default>{default_xml()}</default>
      <worldbody>{robot_xml()}</worldbody>
    </mujoco>
    """
