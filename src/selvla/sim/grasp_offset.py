"""Where the tool stands against the grasp the workflow makes: the geometry of a grasp.

A missed grasp closes the fingers where they hold nothing (`selvla.eval.report.grasps`). To say
how it missed, `GraspGoals.offset` places the tool centre point (`tcp`, between the finger
pads) in the frame of the nearest of the task's grasps: the goal of every stage of its plan
that a `grasping` stage follows, read from the world now (the object where it lies). Four
numbers, `GRASP_OFFSET`:

- along the fingers' closing axis (tool y): the jaw's 8 cm opening absorbs a few cm here;
- across it (tool x): the pads are 22 mm wide, so past ~1 cm plus the object's half width the
  fingers close beside the object;
- up, above the grasp point (the pads are 30 mm tall);
- the tool's yaw error, modulo a half turn (the jaw is symmetric).

Only the evaluation reads it (env info `INFO_GRASP_OFFSET`); no policy sees it.
"""

import itertools
import math

import mujoco
import numpy as np

from selvla.core.constants import GRASP_OFFSET
from selvla.sim import robot
from selvla.sim.expert import nearest_half_turn, tool_yaw
from selvla.sim.tasks.base import Stage, ToolGoal


def grasp_moves(plan: list[Stage]) -> list[int]:
    """Indices of the moves onto a grasp in `plan`: the stages with a goal that a `grasping`
    stage follows."""
    return [
        i
        for i, (stage, after) in enumerate(itertools.pairwise(plan))
        if after.phase == "grasping" and stage.goal is not None
    ]


def grasp_axes(yaw: float) -> np.ndarray:
    """float64[2, 2]: the horizontal unit vectors of a grasp's frame at `yaw` (rows: along the
    fingers' closing axis, tool y, and across it, tool x). `axes @ d` projects a world offset
    into the frame, `axes.T @ (along, across)` maps one back."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[s, -c], [c, s]])


class GraspGoals:
    """The grasps of one episode's plan (`Task.plan()`, built after the task's reset)."""

    def __init__(self, plan: list[Stage]) -> None:
        self.goals: list[ToolGoal] = [
            goal for i in grasp_moves(plan) if (goal := plan[i].goal) is not None
        ]

    def offset(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """float64[4] (`GRASP_OFFSET`): the tcp against the grasp nearest it horizontally;
        NaN for a plan without grasps."""
        if not self.goals:
            return np.full(len(GRASP_OFFSET), np.nan)
        tcp = np.asarray(data.site(robot.TCP_SITE).xpos)
        goals = [goal(model, data) for goal in self.goals]
        position, yaw = min(goals, key=lambda g: float(np.linalg.norm(tcp[:2] - g[0][:2])))
        d = tcp - np.asarray(position)
        tool = tool_yaw(data)
        along, across = grasp_axes(yaw) @ d[:2]
        yaw_error = tool - nearest_half_turn(yaw, tool)
        return np.array([along * 1e3, across * 1e3, d[2] * 1e3, math.degrees(yaw_error)])
