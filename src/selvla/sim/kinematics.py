"""Forward kinematics of the arm: 6 joint angles → the tool-tip (`tcp` site) position.

Owns a robot-only MuJoCo model, compiled once, with the work cell's kinematics (the same
`robot.standalone_xml` the IK solves on) and the base at the world origin. Knows nothing of
tasks, objects or the gripper's opening: the tcp sits between the finger pads whatever their
travel, so the gripper command does not move it.
"""

import functools

import mujoco
import numpy as np

from selvla.core.errors import InvalidValueError
from selvla.sim import robot

ARM_DOF = len(robot.ARM_JOINTS)


@functools.cache
def _arm_model() -> tuple[mujoco.MjModel, np.ndarray, int]:
    """The robot-only model, the qpos address of each arm joint, and the tcp site's id."""
    model = mujoco.MjModel.from_xml_string(robot.standalone_xml())
    addresses = np.array([model.joint(name).qposadr[0] for name in robot.ARM_JOINTS], dtype=int)
    return model, addresses, model.site(robot.TCP_SITE).id


def tcp_position(q_arm: np.ndarray) -> np.ndarray:
    """Tool-tip positions in m (world frame) of joint angles in rad.

    q_arm: float[..., 6] (a trailing gripper column, float[..., 7], is ignored).
    Returns float64[..., 3].
    """
    q = np.asarray(q_arm, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] not in (ARM_DOF, ARM_DOF + 1):
        raise InvalidValueError(
            f"joint angles must be [..., {ARM_DOF}] (or with a gripper), got {q.shape}"
        )
    model, addresses, site = _arm_model()
    data = mujoco.MjData(model)  # per call: callers may run in threads
    flat = q[..., :ARM_DOF].reshape(-1, ARM_DOF)
    positions = np.empty((len(flat), 3))
    for row, angles in enumerate(flat):
        data.qpos[addresses] = angles
        mujoco.mj_kinematics(model, data)
        positions[row] = data.site_xpos[site]
    return positions.reshape(*q.shape[:-1], 3)
