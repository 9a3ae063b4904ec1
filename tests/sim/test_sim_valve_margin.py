"""The valve expert succeeds with margin: its final lever angle, the turn made in the grip and
its press depth clear their thresholds by at least MARGIN on several seeds (a turn that ended
2 % past OPEN_ENOUGH failed under any error)."""

import numpy as np
import pytest

from selvla.sim import robot
from selvla.sim.env import WorkCellEnv
from selvla.sim.tasks.valve_operation import OPEN_ENOUGH, PRESSED_DEPTH, TURNED_IN_GRIP

MARGIN = 1.15


@pytest.mark.parametrize("seed", [0, 1, 2, 50000])
def test_the_valve_expert_clears_every_threshold_with_margin(seed):
    env = WorkCellEnv("valve_operation", views=())
    env.reset(seed=seed)
    task = env.task
    depth = 0.0
    info: dict = {}
    actions = []
    for _ in range(env.max_steps):
        actions.append(env.expert_action())
        _, _, terminated, truncated, info = env.step(actions[-1])
        depth = max(depth, -float(env.data.qpos[task._slide]))
        if terminated or truncated:
            break
    assert all(info["subtask_success"].values()), info["subtask_success"]
    angle = float(env.data.qpos[task._hinge[task.hot]])
    assert angle >= MARGIN * OPEN_ENOUGH, angle
    assert task.turned_in_grip[task.hot] >= MARGIN * TURNED_IN_GRIP
    assert depth >= MARGIN * PRESSED_DEPTH, depth
    # The longer turn must not wind the tool roll into its stop on the way to the button.
    joints = np.array(actions)[:, :6]
    assert np.all(joints > robot.ARM_RANGES[:, 0] + 0.2) and np.all(
        joints < robot.ARM_RANGES[:, 1] - 0.2
    )
