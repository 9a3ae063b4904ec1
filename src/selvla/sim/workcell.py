"""The work cell: table, lights, fixed cameras and the robot, around a task's objects.

Owns the physics options (timestep, contact model), the rendering options that keep offscreen
rendering fast (no shadows, no multisampling) and the fixed `external` and `thermal` cameras.
Knows nothing of which task runs, beyond the object XML a task hands it.
"""

import mujoco
import numpy as np

from selvla.core.constants import FPS
from selvla.sim import robot

SUBSTEPS = 34
"""Physics steps per control step: 15 Hz × 34 = 510 Hz physics."""

TIMESTEP = 1.0 / (FPS * SUBSTEPS)

EXTERNAL_CAMERA = "external"
THERMAL_CAMERA = "thermal"


def look_at(eye: np.ndarray, target: np.ndarray) -> str:
    """MJCF `xyaxes` of a camera at `eye` looking at `target` with world z up."""
    forward = np.asarray(target, float) - np.asarray(eye, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return " ".join(f"{v:.4f}" for v in (*right, *up))


def _camera(name: str, eye: tuple[float, ...], target: tuple[float, ...], fovy: float) -> str:
    axes = look_at(np.array(eye), np.array(target))
    pos = " ".join(map(str, eye))
    return f'<camera name="{name}" pos="{pos}" xyaxes="{axes}" fovy="{fovy}"/>'


def build_model(objects_xml: str, name: str) -> mujoco.MjModel:
    """Compile the work cell around `objects_xml` (worldbody content of a task)."""
    xml = f"""
    <mujoco model="selvla_{name}">
      <compiler angle="radian" autolimits="true"/>
      <option timestep="{TIMESTEP:.8f}" integrator="implicitfast" cone="elliptic"
              impratio="10" noslip_iterations="0"/>
      <visual>
        <quality shadowsize="0" offsamples="0" numslices="12" numstacks="6" numquads="1"/>
        <map znear="0.001" zfar="8"/>
        <headlight ambient="0.45 0.45 0.45" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
        <global offwidth="224" offheight="224"/>
      </visual>
      <default>
        <geom solref="0.004 1"/>
        {robot.default_xml()}
      </default>
      <worldbody>
        <light name="top" pos="0.4 0 1.6" dir="0 0 -1" directional="true" castshadow="false"
               diffuse="0.5 0.5 0.5" specular="0.05 0.05 0.05"/>
        <geom name="table" type="plane" size="1.2 1.2 0.02" rgba="0.62 0.6 0.56 1"
              friction="0.9 0.005 0.0001"/>
        {_camera(EXTERNAL_CAMERA, (1.05, -0.55, 0.7), (0.38, 0.0, 0.02), 52)}
        {_camera(THERMAL_CAMERA, (0.78, 0.0, 0.5), (0.40, 0.0, 0.0), 50)}
        {robot.robot_xml()}
        {objects_xml}
      </worldbody>
      {robot.actuator_xml()}
    </mujoco>
    """
    return mujoco.MjModel.from_xml_string(xml)
