"""Inverse kinematics of the arm with mink: a tool pose → 6 target joint angles.

Owns a robot-only MuJoCo model (objects must not enter the IK problem) and the tool-down
orientation convention. Knows nothing of tasks or the expert's phases.
"""

import mink
import mujoco
import numpy as np

from selvla.sim import robot


def tool_down_quat(yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the tool pointing down (tool z = -world z), rotated `yaw`
    about the world vertical; the fingers then close along (sin yaw, -cos yaw, 0)."""
    half = 0.5 * yaw
    # Rz(yaw) * Rx(pi), written out.
    return np.array([0.0, np.cos(half), np.sin(half), 0.0])


class ArmIK:
    """Differential IK to a tool-down target, warm-started from the previous solution."""

    def __init__(self, iterations: int = 6, dt: float = 0.05) -> None:
        self.model = mujoco.MjModel.from_xml_string(robot.standalone_xml())
        self.configuration = mink.Configuration(self.model)
        self.frame_task = mink.FrameTask(
            frame_name=robot.TCP_SITE,
            frame_type="site",
            position_cost=1.0,
            orientation_cost=0.3,
            lm_damping=1e-3,
        )
        self.posture_task = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.iterations = iterations
        self.dt = dt
        self._arm_dofs = np.array(
            [self.model.joint(name).qposadr[0] for name in robot.ARM_JOINTS], dtype=int
        )
        home = np.zeros(self.model.nq)
        home[self._arm_dofs] = robot.HOME_QPOS
        self.posture_task.set_target(home)

    def solve(self, q_arm: np.ndarray, position: np.ndarray, yaw: float) -> np.ndarray:
        """Joint angles float64[6] that put the tcp at `position` (m, world) pointing down with
        `yaw` (rad), starting from `q_arm` float64[6]."""
        q = np.zeros(self.model.nq)
        q[self._arm_dofs] = q_arm
        self.configuration.update(q)
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3(tool_down_quat(yaw)), np.asarray(position, dtype=np.float64)
        )
        self.frame_task.set_target(target)
        tasks = [self.frame_task, self.posture_task]
        for _ in range(self.iterations):
            velocity = mink.solve_ik(
                self.configuration, tasks, self.dt, solver="daqp", limits=self.limits
            )
            self.configuration.integrate_inplace(velocity, self.dt)
        return self.configuration.q[self._arm_dofs].copy()

    def tcp_position(self, q_arm: np.ndarray) -> np.ndarray:
        """Forward kinematics: the tcp position float64[3] for joint angles `q_arm`."""
        q = np.zeros(self.model.nq)
        q[self._arm_dofs] = q_arm
        self.configuration.update(q)
        return self.configuration.get_transform_frame_to_world(robot.TCP_SITE, "site").translation()
