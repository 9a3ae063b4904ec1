"""The recovering expert: the scripted expert made to read the arm's state and the world's.

`ScriptedExpert` plans from its own previous command and advances its stages by a clock, so it
cannot label a state that another actor (a policy, noise) led to: its waypoints run ahead of a
slow tool, a move that never arrives ends by timeout and the gripper closes on nothing, and a
dropped object is never picked up again. DAgger needs a label for every state a policy visits
(`selvla.eval.dagger`), so the `RecoveringExpert` changes five things:

- **Progress read from the world.** After every step it asks the task which stage the world calls
  for (`Task.resume`: what the fingers hold, whether an object is already lifted, over its
  destination or placed, the valve's grip and hinge). When the answer differs from its own stage
  for `CONFIRM_STEPS` steps in a row (a grasp detector's debounce), it jumps there: a dropped
  battery is approached and grasped again, a slipped lever is grasped again, a battery the policy
  already carries is carried on. Likewise an approach the policy cut short, the tool strayed
  from it and already above the next move's goal (within `ABOVE_M`), goes on to that move, and
  a move onto a grasp goes on to the grasp once the policy closes the gripper within `NEAR_M`
  of the move's goal (the label then closes with it instead of telling it to open).
- **A move ends when the tool arrives**: within the expert's tolerance, or within `NEAR_M`
  once the move is overdue; never by the clock alone, far from its goal, so the gripper does
  not close on nothing, and until the tool is near the label keeps saying where to go. A move
  planned from the tool (another actor drove it) that only leads on to another move (an
  approach, a lift, a transport: a via point) ends within `NEAR_M` at once: held to the
  expert's 8 mm there, a policy that hovers 1-2 cm off the pre-grasp pose was labelled "stay
  here" until it left, and learnt to hover.
- **Plans from where the tool is.** After a jump, and whenever the tool strays more than
  `REPLAN_M` from the waypoint the expert commanded at the previous step, the stage is planned
  afresh from the measured tool pose (the IK warm-started from the measured joint angles).
- **Such a plan moves at cruise speed from its first step** (the expert's tool speed along the
  path, the yaw at its yaw rate), so a label in a strayed state says "head for the goal", not
  the minimum-jerk profile's near-standstill start.
- **The plan waits for a lagging tool.** While the tool trails the waypoint commanded at the
  previous step by more than `LAG_M` or `LAG_RAD`, the plan's clock stands still, so a label
  never runs more than about one step ahead of a slow tool. Without it the labels of a slow
  policy ran ahead until the tool "strayed" and then snapped back to it (a sawtooth), and a turn,
  never planned afresh, ran on alone. (One DAgger round on such labels took the recipe's policy
  from 31 % to 2 %; with this and the via points, to 8 %: docs/competence.md
  measures why the round still fails.)

On its own clean rollouts none of this fires: its tracking lag peaks at ~21 mm and 0.11 rad (the
valve turn under load; 6 episodes per task) under LAG_M, LAG_RAD and REPLAN_M, no world check
contradicts it, no move outlasts its timeout. A test checks that it then acts exactly as
`ScriptedExpert` does, so it could record the same demonstrations.

Knows nothing of rendering, datasets or policies; the task supplies the plan and `resume`.
"""

import math

import mujoco
import numpy as np

from selvla.core.constants import FPS
from selvla.sim import robot
from selvla.sim.expert import ScriptedExpert, tool_yaw

CONFIRM_STEPS = 3
"""Control steps (0.2 s) the world must call for another stage before the expert jumps there."""

NEAR_M = 0.025
"""An overdue move ends once the tool is this close (m) to its goal: noise or a policy that
never settles within the expert's 8 mm still gets on with the task."""

LAG_M = 0.03
"""The plan waits while the tool is farther than this (m) from the waypoint commanded at the
previous step: ~1.4x the expert's own worst tracking lag (21 mm)."""

LAG_RAD = 0.2
"""The plan waits while the tool's yaw is farther than this (rad) from the yaw commanded at the
previous step: ~1.9x the expert's own worst yaw lag (0.11 rad, turning the valve lever)."""

ABOVE_M = 0.03
"""A tool this close (m, horizontally) to the goal of the move after an approach is above it."""

REPLAN_M = 0.04
"""The tool has strayed once it is this far (m) from the waypoint commanded at the previous
step: about twice the expert's own worst tracking lag (21 mm at full speed, measured over the
moves of 3 episodes per task), so the expert's own motion never counts as straying."""


class RecoveringExpert(ScriptedExpert):
    """`ScriptedExpert` that resumes its plan from the world state (same arguments)."""

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self._cruise = False
        self._commanded: tuple[np.ndarray, float] | None = None
        self._wanted, self._streak = 0, 0
        super().reset(model, data)

    def _start_stage(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        super()._start_stage(model, data)
        self._cruise = False
        self._commanded = None

    def _stage_done(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        stage = self.stage
        if stage.goal is None or stage.until is not None:
            return super()._stage_done(model, data)
        error = float(np.linalg.norm(data.site(robot.TCP_SITE).xpos - self.goal_pos))
        after = self._next_stage
        if self._cruise and after is not None and after.goal is not None and error < NEAR_M:
            return True  # a via point: the next stage moves on from here
        near = error < self.tolerance or (self.overdue and error < NEAR_M)
        return self.planned_time_over and near

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Advance the stage machine after one control step; then jump to the stage the world
        calls for once it has called for it CONFIRM_STEPS steps in a row, or plan the stage
        afresh from the tool if the tool strayed."""
        strayed = self._strayed(data)
        super().observe(model, data)
        wanted = self.task.resume(model, data, self.index, strayed)
        if wanted == self.index and (
            self._grasp_begun(model, data) or (strayed and self._above_next_move(model, data))
        ):
            wanted = self.index + 1
        if wanted == self.index:
            self._streak = 0
        else:
            self._streak = self._streak + 1 if wanted == self._wanted else 1
        self._wanted = wanted
        if self._streak >= CONFIRM_STEPS:
            self.index, self._streak = wanted, 0
            self.plan_from_tool(model, data)
        elif strayed and not self.stage.turn:  # a turn planned afresh would turn again
            self.plan_from_tool(model, data)

    def _above_next_move(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Whether the stage is an approach, the next one a move, and the tool within ABOVE_M
        of that move's goal, horizontally."""
        after = self._next_stage
        if self.stage.phase != "approaching" or after is None or after.goal is None or after.turn:
            return False
        goal = np.asarray(after.goal(model, data)[0])
        return bool(np.linalg.norm(data.site(robot.TCP_SITE).xpos[:2] - goal[:2]) < ABOVE_M)

    def _grasp_begun(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Whether the stage is a move onto a grasp and the gripper is commanded closed with
        the tool within NEAR_M of the move's goal."""
        return (
            self.moving_onto_grasp
            and robot.commanded_closed(data)
            and float(np.linalg.norm(data.site(robot.TCP_SITE).xpos - self.goal_pos)) < NEAR_M
        )

    def _strayed(self, data: mujoco.MjData) -> bool:
        """Whether the tool is farther than REPLAN_M from the waypoint of the previous step."""
        return self._commanded is not None and self._distance(data) > REPLAN_M

    def _plan_waits(self, data: mujoco.MjData) -> bool:
        """Whether the tool trails the previous step's waypoint by more than LAG_M or LAG_RAD."""
        if self._commanded is None:
            return False
        yaw_error = math.remainder(self._commanded[1] - tool_yaw(data), math.tau)
        return self._distance(data) > LAG_M or abs(yaw_error) > LAG_RAD

    def _distance(self, data: mujoco.MjData) -> float:
        """Distance (m) of the tool from the waypoint commanded at the previous step."""
        assert self._commanded is not None
        return float(np.linalg.norm(data.site(robot.TCP_SITE).xpos - self._commanded[0]))

    def plan_from_tool(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Plan the current stage afresh from the measured tool pose, at cruise speed (also
        for an actor that drove the arm and hands it back, `selvla.sim.early_close`)."""
        self.goal_pos = data.site(robot.TCP_SITE).xpos.copy()
        self.goal_yaw = tool_yaw(data)
        assert self._arm_qpos is not None
        self.q_command = data.qpos[self._arm_qpos].copy()
        self._start_stage(model, data)
        self._cruise = True

    def _waypoint(self) -> tuple[np.ndarray, float]:
        if not self._cruise:
            return super()._waypoint()
        position = self._path_point(min((self.k + 1) * self.speed / FPS, self._cumulative[-1]))
        turn = self.goal_yaw - self.start_yaw
        yaw_step = (self.k + 1) * self.yaw_speed / FPS
        yaw = self.start_yaw + math.copysign(min(yaw_step, abs(turn)), turn)
        return position, yaw

    def action(self) -> np.ndarray:
        """float32[7]: 6 target joint angles (rad) + gripper command for the current step."""
        action = super().action()
        position, yaw = self._waypoint()
        self._commanded = position.copy(), yaw
        return action
