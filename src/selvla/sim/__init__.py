"""The simulated multi-sensor work cell: three tasks, four sensors, scripted experts.

Public API (the contract the other parts code against):
- `TASK_NAMES`, `get_task_spec(name) -> TaskSpec`
- `make_env(task, image_size=64, views=VIEWS, **kw) -> gymnasium.Env` (`import selvla`
  registers them as `selvla/BatterySorting-v0`, `selvla/WireSelection-v0`,
  `selvla/ValveOperation-v0`: `ENV_IDS`)
- `run_expert(task, seed, image_size=64, views=VIEWS, action_noise=None, actor=None) -> Episode`,
  with `JointNoise` and `action_scale(env)` for DART-style collection, and `actor` for DAgger
  (another actor executes, the expert labels; `make_env(..., expert="recovering")` gives an
  expert that reads the world and can label any state), and `EarlyClose`, the actor whose
  premature grasps make recovery demonstrations

Knows nothing of datasets, models or training.
"""

import os

# Headless machines have no display for GLFW; EGL renders offscreen. MuJoCo reads this when it
# is first imported, so it is set before anything here imports it.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

from selvla.core.constants import ENV_IDS
from selvla.sim.early_close import EarlyClose
from selvla.sim.env import WorkCellEnv, make_env
from selvla.sim.joint_noise import JointNoise
from selvla.sim.rollout import run_expert
from selvla.sim.tasks import TASKS, task_spec
from selvla.sim.tasks.base import TaskSpec
from selvla.sim.tolerance import action_scale

TASK_NAMES = tuple(TASKS)


def get_task_spec(name: str) -> TaskSpec:
    """The spec of a task (prompt, phases, oracle rule, sub-tasks); unknown names list the
    valid ones."""
    return task_spec(name)


__all__ = [
    "ENV_IDS",
    "TASK_NAMES",
    "EarlyClose",
    "JointNoise",
    "TaskSpec",
    "WorkCellEnv",
    "action_scale",
    "get_task_spec",
    "make_env",
    "run_expert",
]
