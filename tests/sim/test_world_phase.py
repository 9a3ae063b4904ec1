"""The phase read from the world: it follows the expert's own on its rollouts, and under a
policy that stalls or moves early it follows what the robot does, not the expert's clock."""

import numpy as np
import pytest

from selvla.core.constants import (
    INFO_GRIPPER_CLOSED,
    INFO_GRIPPING,
    INFO_STAGE_INDEX,
    INFO_WORLD_ORACLE_CAMERAS,
    INFO_WORLD_PHASE,
    INFO_WORLD_PHASE_INDEX,
    PHASES,
)
from selvla.sim import TASK_NAMES, make_env
from selvla.sim.decisions import world_phase_agreement


@pytest.fixture(scope="module", params=TASK_NAMES)
def env(request):
    env = make_env(request.param, views=())
    yield env
    env.close()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_world_phase_agrees_with_the_expert_on_its_rollouts(task):
    agreement = world_phase_agreement(task, seeds=1)["clean"]
    assert agreement["frames"] > 100
    assert agreement["stage"] >= 0.95 and agreement["phase"] >= 0.95


def test_info_reports_the_world_phase_and_its_labels(env):
    _, info = env.reset(seed=0)
    spec = env.task_spec
    assert info[INFO_WORLD_PHASE] == spec.phases[0] == PHASES[info[INFO_WORLD_PHASE_INDEX]]
    for _ in range(40):
        _, _, _, _, info = env.step(env.expert_action())
        world = info[INFO_WORLD_PHASE]
        assert np.array_equal(info[INFO_WORLD_ORACLE_CAMERAS], spec.oracle_labels(world))
        assert PHASES[info[INFO_WORLD_PHASE_INDEX]] == world


def _hold(env, gripper):
    """An action that keeps the arm where it is, with the given gripper command."""
    action = np.empty(7, dtype=np.float32)
    action[:6] = env.data.qpos[env._arm_qpos]
    action[6] = gripper
    return action


def test_a_stalled_policy_stalls_the_world_phase_not_the_experts(env):
    _, info = env.reset(seed=1)
    for _ in range(80):
        _, _, _, _, info = env.step(_hold(env, 0.0))
    # The expert's stage machine has moved on by timeout; the robot has not moved.
    assert info[INFO_STAGE_INDEX] > 0
    assert env.world_phase.index == 0 and info[INFO_WORLD_PHASE] == env.task_spec.phases[0]


def test_closing_the_gripper_early_moves_to_the_grasp(env):
    env.reset(seed=2)
    env.step(_hold(env, 0.0))
    _, _, _, _, info = env.step(_hold(env, 1.0))
    grasp = env.task_spec.phases.index("grasping")
    assert env.world_phase.index == grasp and info[INFO_WORLD_PHASE] == "grasping"


def test_a_policy_that_never_holds_still_still_moves_through_the_phases():
    """Under joint noise (no target is ever held still) the world phase advances on the tool
    leaving each goal, so its labels stay close to the expert's (measured on this seed with the
    transporting rule of the decision map: labels 0.876, stages 0.806)."""
    noisy = world_phase_agreement("battery_sorting", seeds=0, noise_seeds=1)["joint_noise_0.05"]
    assert noisy["oracle_labels"] >= 0.85 and noisy["stage"] >= 0.7


def test_info_tells_a_grasp_that_holds_from_one_on_nothing(env):
    """The expert's grasps hold; a gripper closed where the arm starts grips nothing."""
    _, info = env.reset(seed=3)
    assert not info[INFO_GRIPPER_CLOSED] and not info[INFO_GRIPPING]
    held = False
    for _ in range(120):
        _, _, _, _, info = env.step(env.expert_action())
        held = held or (info[INFO_GRIPPER_CLOSED] and info[INFO_GRIPPING])
    assert held
    env.reset(seed=3)
    for _ in range(10):
        _, _, _, _, info = env.step(_hold(env, 1.0))
    assert info[INFO_GRIPPER_CLOSED] and not info[INFO_GRIPPING]
