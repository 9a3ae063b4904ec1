"""The scripted expert: executes a task's stages from privileged state, with mink IK.

It is also the env's phase tracker: the env calls `observe` after every step and reads `phase`,
and `run_expert` asks the same object for its `action`, so the annotated phase and the expert's
decision agree frame by frame. Stage progress advances with observed steps, not with actions,
so the tracker keeps following (as an estimate) when another policy drives the robot.

Knows nothing of rendering or Gymnasium; the task supplies the plan.
"""

import math

import mujoco
import numpy as np

from selvla.core.constants import ACTION_DIM, FPS, GRIPPER
from selvla.core.errors import InvalidValueError
from selvla.sim import robot
from selvla.sim.ik import ArmIK
from selvla.sim.tasks.base import Stage, Task


def min_jerk(t: float) -> float:
    """Minimum-jerk progress in [0, 1] for normalised time t in [0, 1]."""
    t = min(max(t, 0.0), 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t**2)


def nearest_half_turn(yaw: float, reference: float) -> float:
    """`yaw` ± k·π closest to `reference`: the parallel-jaw gripper is symmetric under π."""
    return yaw + math.pi * round((reference - yaw) / math.pi)


def tool_yaw(data: mujoco.MjData) -> float:
    """Yaw (rad) of the tool x axis about world z."""
    xmat = data.site(robot.TCP_SITE).xmat.reshape(3, 3)
    return float(math.atan2(xmat[1, 0], xmat[0, 0]))


class ScriptedExpert:
    """Stage machine over a task's plan.

    Args:
        task: the task whose `plan()` is executed.
        speed: tool speed in m/s along a move.
        yaw_speed: tool yaw rate in rad/s.
        tolerance: a move ends once the tcp is within this distance (m) of its goal.
        timeout: control steps a stage may overrun its planned length before the machine moves
            on anyway (a stuck stage must not stall the episode).
        grasp_settle: control steps the tool stands still at a grasp pose, the gripper open,
            before the grasping stage closes it, so that a learner's close comes with the arm at
            rest there, not on the way down; 0 closes as soon as the move onto the grasp ends.
    """

    def __init__(
        self,
        task: Task,
        speed: float = 0.22,
        yaw_speed: float = 2.5,
        tolerance: float = 0.008,
        timeout: int = 30,
        grasp_settle: int = 0,
    ) -> None:
        if isinstance(grasp_settle, bool) or not isinstance(grasp_settle, int) or grasp_settle < 0:
            raise InvalidValueError(
                f"grasp_settle={grasp_settle!r}: expected a whole number of control steps ≥ 0"
            )
        self.task = task
        self.ik = ArmIK()
        self.speed, self.yaw_speed = speed, yaw_speed
        self.tolerance, self.timeout = tolerance, timeout
        self.grasp_settle = grasp_settle
        self._arm_qpos: np.ndarray | None = None

    # --- stage bookkeeping -------------------------------------------------------------------
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Start the plan from the current state."""
        self._arm_qpos = np.array([model.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
        self.stages: list[Stage] = self.task.plan()
        self.index = 0
        self.q_command = data.qpos[self._arm_qpos].copy()
        self.goal_pos = data.site(robot.TCP_SITE).xpos.copy()
        self.goal_yaw = tool_yaw(data)
        self._start_stage(model, data)

    @property
    def stage(self) -> Stage:
        return self.stages[self.index]

    @property
    def phase(self) -> str:
        return self.stage.phase

    def _start_stage(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.k = 0
        self.start_pos, self.start_yaw = self.goal_pos.copy(), self.goal_yaw
        stage = self.stage
        if stage.goal is not None:
            position, yaw = stage.goal(model, data)
            self.goal_pos = np.asarray(position, dtype=np.float64)
            self.goal_yaw = (
                self.start_yaw + stage.turn
                if stage.turn
                else nearest_half_turn(yaw, self.start_yaw)
            )
        points = [self.start_pos]
        if stage.clearance is not None:
            height = max(stage.clearance, self.start_pos[2], self.goal_pos[2])
            points += [
                np.array([*self.start_pos[:2], height]),
                np.array([*self.goal_pos[:2], height]),
            ]
        points.append(self.goal_pos)
        self._path = np.array(points)
        segments = np.linalg.norm(np.diff(self._path, axis=0), axis=1)
        self._cumulative = np.concatenate([[0.0], np.cumsum(segments)])
        seconds = max(
            self._cumulative[-1] / self.speed, abs(self.goal_yaw - self.start_yaw) / self.yaw_speed
        )
        self.duration = max(stage.steps, math.ceil(seconds * FPS))
        self.settle = self.grasp_settle if self.moving_onto_grasp else 0

    @property
    def _next_stage(self) -> Stage | None:
        """The stage after the current one; None in the last."""
        return self.stages[self.index + 1] if self.index + 1 < len(self.stages) else None

    @property
    def moving_onto_grasp(self) -> bool:
        """Whether the stage is a move with the gripper open and the next one a grasp (the
        gripper closing in place)."""
        after = self._next_stage
        return (
            after is not None
            and self.stage.goal is not None
            and after.goal is None
            and after.gripper >= robot.GRIPPER_THRESHOLD
            and self.stage.gripper < robot.GRIPPER_THRESHOLD
        )

    @property
    def overdue(self) -> bool:
        """Whether the stage has overrun its planned length (and settle) by `timeout` steps."""
        return self.k >= self.duration + self.settle + self.timeout

    @property
    def planned_time_over(self) -> bool:
        """Whether a move's planned time, and the settle at a grasp pose after it, are over (its
        waypoint is at the goal from step `duration - 1` on)."""
        return self.k >= self.duration + 1 + self.settle

    def _stage_done(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        stage = self.stage
        overdue = self.overdue
        if stage.until is not None:
            return overdue or (self.k >= self.duration and stage.until(model, data))
        if stage.goal is None:
            return self.k >= self.duration
        error = float(np.linalg.norm(data.site(robot.TCP_SITE).xpos - self.goal_pos))
        return overdue or (self.planned_time_over and error < self.tolerance)

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Advance the stage machine after one control step of the env."""
        self.k += 0 if self._plan_waits(data) else 1
        if self._stage_done(model, data) and self.index < len(self.stages) - 1:
            self.index += 1
            self._start_stage(model, data)

    def _plan_waits(self, data: mujoco.MjData) -> bool:
        """Whether the plan's clock stands still this step; the scripted expert's never does."""
        return False

    # --- the policy ----------------------------------------------------------------------------
    def _waypoint(self) -> tuple[np.ndarray, float]:
        progress = min_jerk((self.k + 1) / self.duration)
        total = self._cumulative[-1]
        position = self._path[-1] if total <= 1e-9 else self._path_point(progress * total)
        yaw = self.start_yaw + progress * (self.goal_yaw - self.start_yaw)
        return position, yaw

    def _path_point(self, distance: float) -> np.ndarray:
        """float64[3]: the point `distance` (m) along the stage's path from its start."""
        segment = int(np.searchsorted(self._cumulative, distance, side="right") - 1)
        segment = min(segment, len(self._path) - 2)
        length = self._cumulative[segment + 1] - self._cumulative[segment]
        fraction = 0.0 if length <= 0 else (distance - self._cumulative[segment]) / length
        return self._path[segment] + fraction * (self._path[segment + 1] - self._path[segment])

    def action(self) -> np.ndarray:
        """float32[7]: 6 target joint angles (rad) + gripper command for the current step."""
        position, yaw = self._waypoint()
        self.q_command = self.ik.solve(self.q_command, position, yaw)
        q = np.clip(self.q_command, robot.ARM_RANGES[:, 0], robot.ARM_RANGES[:, 1])
        action = np.empty(ACTION_DIM, dtype=np.float32)
        action[:6] = q
        action[GRIPPER] = self.stage.gripper
        return action
