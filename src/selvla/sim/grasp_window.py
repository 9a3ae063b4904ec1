"""The grasp window: how far from its grasp point the expert may close and still succeed.

A policy's grasps land some way off the expert's (`selvla.sim.grasp_offset` says where). How much
of that the work cell forgives is the cell's own property, not a policy's. `window_episode` runs
the scripted expert with the goal of every move onto a grasp (a stage that a `grasping` stage
follows, the grasps `GraspGoals` reads) displaced by one fixed offset in that grasp's frame: the
first three axes of `GRASP_OFFSET`, along the fingers' closing axis, across it (along a wire or a
handle), and up. The objects, the physics and the scoring are the task's own; only where the
expert closes changes, and it still lifts and carries from there as it would.

The displacement applies from the expert's reset on: no task's first stage is a move onto a
grasp, so every displaced goal is computed when its stage starts. Knows nothing of policies.
"""

from collections.abc import Sequence
from dataclasses import replace

import mujoco
import numpy as np

from selvla.core.constants import INFO_SUBTASK_SUCCESS
from selvla.core.errors import InvalidValueError
from selvla.sim.env import WorkCellEnv
from selvla.sim.grasp_offset import grasp_axes, grasp_moves
from selvla.sim.recovering_expert import RecoveringExpert
from selvla.sim.tasks.base import Stage, ToolGoal

WINDOW_AXES = ("along", "across", "up")
"""The axes an offset is given in (`GRASP_OFFSET`'s first three, in m here)."""

WINDOW_OFFSETS_MM = (-30.0, -20.0, -10.0, 10.0, 20.0, 30.0)
"""Default displacements per axis (mm), each axis on its own."""


def displaced(goal: ToolGoal, offset_m: Sequence[float]) -> ToolGoal:
    """`goal` moved by `offset_m` = (along, across, up) in m, in the frame of its own yaw
    (`grasp_axes`, the frame `GraspGoals.offset` measures in)."""
    along, across, up = (float(v) for v in offset_m)

    def goal_displaced(model: mujoco.MjModel, data: mujoco.MjData):
        position, yaw = goal(model, data)
        x, y = np.asarray(position[:2]) + grasp_axes(yaw).T @ (along, across)
        return [x, y, position[2] + up], yaw

    return goal_displaced


def displaced_grasps(plan: list[Stage], offset_m: Sequence[float]) -> list[Stage]:
    """`plan` with the goal of every move onto a grasp displaced by `offset_m` (m)."""
    moves = grasp_moves(plan)
    if 0 in moves:
        raise InvalidValueError("the plan starts with a move onto a grasp: its goal is already set")
    return [
        replace(stage, goal=displaced(stage.goal, offset_m))
        if i in moves and stage.goal is not None
        else stage
        for i, stage in enumerate(plan)
    ]


def window_episode(env: WorkCellEnv, seed: int, offset_m: Sequence[float]) -> dict[str, bool]:
    """Sub-task name → success of the expert's episode from `seed` with its grasps displaced.

    `env` must run the scripted expert (the default), whose plan is fixed at its reset.
    """
    if isinstance(env.expert, RecoveringExpert):
        raise InvalidValueError(
            "the grasp window needs the scripted expert: the recovering one replans"
        )
    if len(offset_m) != len(WINDOW_AXES):
        raise InvalidValueError(f"offset {offset_m!r}: expected {len(WINDOW_AXES)} values (m)")
    env.reset(seed=seed)
    env.expert.stages = displaced_grasps(env.expert.stages, offset_m)
    while True:
        _, _, terminated, truncated, info = env.step(env.expert_action())
        if terminated or truncated:
            return {k: bool(v) for k, v in info[INFO_SUBTASK_SUCCESS].items()}


def axis_offset(axis: str, millimetres: float) -> np.ndarray:
    """float64[3]: an offset of `millimetres` along one of `WINDOW_AXES`, in m."""
    if axis not in WINDOW_AXES:
        raise InvalidValueError(f"grasp window axis {axis!r}: expected one of {WINDOW_AXES}")
    offset = np.zeros(len(WINDOW_AXES))
    offset[WINDOW_AXES.index(axis)] = millimetres / 1000
    return offset
