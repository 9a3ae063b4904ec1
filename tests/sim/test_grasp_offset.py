"""The grasp geometry an evaluation reports: the tool against the nearest grasp of the plan."""

import math

import mujoco
import numpy as np
import pytest

from selvla.core.constants import INFO_GRASP_OFFSET, INFO_GRIPPER_CLOSED
from selvla.sim import make_env, robot
from selvla.sim.grasp_offset import GraspGoals
from selvla.sim.tasks.base import Stage

TOOL = f"""<mujoco><worldbody><body><freejoint/><geom size="0.01"/>
<site name="{robot.TCP_SITE}"/></body></worldbody></mujoco>"""


def test_offsets_are_in_the_frame_of_the_nearest_grasp():
    model = mujoco.MjModel.from_xml_string(TOOL)
    data = mujoco.MjData(model)
    g = 0.3
    goal = np.array([0.1, 0.2, 0.05])
    closing, width = (
        np.array([math.sin(g), -math.cos(g), 0]),
        np.array([math.cos(g), math.sin(g), 0]),
    )
    # 10 mm along the closing axis, 4 mm across it, 20 mm above; the tool yawed a half turn
    # and 0.1 rad past the grasp (the jaw is symmetric under a half turn)
    data.qpos[:3] = goal + 0.010 * closing + 0.004 * width + [0, 0, 0.020]
    yaw = g + math.pi + 0.1
    data.qpos[3:7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    mujoco.mj_forward(model, data)
    plan = [
        Stage("adjusting", lambda m, d: (goal, g), 0.0),
        Stage("grasping", None, 1.0),
        Stage("adjusting", lambda m, d: (np.array([0.5, -0.3, 0.05]), 0.0), 0.0),  # far away
        Stage("grasping", None, 1.0),
        Stage("lifting", lambda m, d: (goal + 0.1, g), 1.0),  # not a grasp
    ]
    along, across, up, yaw_deg = GraspGoals(plan).offset(model, data)
    assert (along, across, up) == pytest.approx((10.0, 4.0, 20.0), abs=1e-6)
    assert yaw_deg == pytest.approx(math.degrees(0.1))
    assert np.isnan(GraspGoals(plan[-1:]).offset(model, data)).all()


def test_the_experts_closes_begin_on_its_grasps():
    for task in ("battery_sorting", "valve_operation"):
        env = make_env(task, views=()).unwrapped
        env.reset(seed=5)
        closes, closed = [], False
        for _ in range(140):
            _, _, _, _, info = env.step(env.expert_action())
            if info[INFO_GRIPPER_CLOSED] and not closed:
                closes.append(info[INFO_GRASP_OFFSET])
            closed = info[INFO_GRIPPER_CLOSED]
        assert np.abs(closes[0][:3]).max() < 2.0 and abs(closes[0][3]) < 2.0, (task, closes[0])
        env.close()
