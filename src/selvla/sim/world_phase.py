"""The phase read from the world: where the robot is in a task's workflow, from what it does.

Owns `WorldPhase`, a monotone tracker over the stages of a task's workflow (the expert plan's
stages, their goal poses computed from the objects' and valves' poses) that advances only on
evidence in the world state:

- a move stage ends once the tool has arrived at the stage's goal pose (within the expert's
  8 mm) under a commanded target that has stopped changing, or, for a policy that never holds
  a target still, once the tool has come near the goal (4 cm) and then left it (by 2 cm);
- a gripper stage ends once the gripper has been commanded to its state for the stage's length
  (a grasp detector's debounce), or once the tool has left the pose it grasped or released at;
- a gripper command that changes against the stage (a policy closing the gripper before the
  tool reached the expert's exact pose) moves on to the next stage that commands it.

It never reads the expert's stage clock or its timeouts, so under a learned policy that stalls
the phase stalls with it, and router agreement is scored against what the robot does, not
against a schedule. On the expert's own rollouts it agrees with the expert's annotation on
almost every frame (`selvla sim world-phase` measures it; `results/world_phase.json`).

Knows nothing of rendering, datasets or policies; the task supplies the stages.
"""

import math

import mujoco
import numpy as np

from selvla.sim import robot
from selvla.sim.tasks.base import Stage, Task

ARRIVED_M = 0.008
"""The tool is at a goal within this distance (m): the expert's own move tolerance."""

SETTLED_RAD = 1e-5
"""The commanded joint targets have stopped changing when no joint's target moved more than
this (rad) over the last step: the expert's minimum-jerk profile still moves its target by
≥ 3e-4 rad on the step before its last, a target held still repeats to within ~1e-7."""

NEAR_M, LEFT_M = 0.04, 0.02
"""A policy's move counts as done once the tool came within NEAR_M of the goal and then moved
LEFT_M farther from it than its closest approach (the expert approaches monotonically, so this
never fires on its rollouts before it arrives)."""

LOOKAHEAD = 3
"""How many stages ahead a gripper command against the stage may move the tracker."""


class WorldPhase:
    """Stage tracker of one task, advanced by the world state after every control step."""

    def __init__(self, task: Task) -> None:
        self.task = task
        self.stages: list[Stage] = []
        self.index = 0

    @property
    def phase(self) -> str:
        """Name of the current stage's phase, one of the task's `spec.phases`."""
        return self.stages[self.index].phase

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Start at the first stage, from the state the episode starts in."""
        self.stages = self.task.plan()
        self.index = 0
        self._gripper = 0.0
        self._pose = data.site(robot.TCP_SITE).xpos.copy()
        self._enter(model, data)

    def _enter(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        stage = self.stages[self.index]
        if stage.goal is not None:
            self._pose = np.asarray(stage.goal(model, data)[0], dtype=np.float64)
        else:  # a gripper stage holds the tool where it is
            self._pose = data.site(robot.TCP_SITE).xpos.copy()
        self._closest = math.inf
        self._steps = 0
        self._commanded = 0
        self._ctrl = data.ctrl[:6].copy()

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData, gripper: float) -> None:
        """Advance after one control step; `gripper` is the step's binary gripper command."""
        stage = self.stages[self.index]
        ctrl = data.ctrl[:6]
        settled = float(np.max(np.abs(ctrl - self._ctrl))) < SETTLED_RAD
        self._ctrl = ctrl.copy()
        self._steps += 1
        self._commanded = self._commanded + 1 if gripper == stage.gripper else 0
        distance = float(np.linalg.norm(data.site(robot.TCP_SITE).xpos - self._pose))
        self._closest = min(self._closest, distance)
        changed, self._gripper = gripper != self._gripper, gripper
        last = len(self.stages) - 1
        if self.index < last and self._done(stage, settled, distance):
            self.index += 1
            self._enter(model, data)
        elif changed and gripper != stage.gripper:
            ahead = range(self.index + 1, min(self.index + 1 + LOOKAHEAD, last + 1))
            match = next((i for i in ahead if self.stages[i].gripper == gripper), None)
            if match is not None:
                self.index = match
                self._enter(model, data)

    def _done(self, stage: Stage, settled: bool, distance: float) -> bool:
        left = self._closest < NEAR_M and distance > self._closest + LEFT_M
        if stage.goal is None:
            return self._commanded >= stage.steps or distance > NEAR_M
        if stage.until is not None:
            return False  # held until the task's own predicate: only the last stage is one
        arrived = self._steps >= 2 and settled and distance < ARRIVED_M
        return arrived or left
