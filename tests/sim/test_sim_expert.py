"""The scripted expert: solves a fixed seed of every task; its motion up to the deciding phase
does not depend on the hidden variable; run_expert records a valid Episode."""

import numpy as np
import pytest

from selvla.core.constants import PHASES, VIEWS
from selvla.core.errors import InvalidValueError
from selvla.sim import TASK_NAMES, get_task_spec, make_env, run_expert
from selvla.sim.expert import min_jerk, nearest_half_turn


@pytest.mark.parametrize("name", TASK_NAMES)
def test_expert_solves_a_fixed_seed(name):
    episode = run_expert(name, seed=7, views=())
    assert all(episode.success.values()), episode.success
    spec = get_task_spec(name)
    assert len(episode) < spec.max_steps
    # Phases appear in the task's workflow order.
    runs = [int(p) for i, p in enumerate(episode.phase) if i == 0 or p != episode.phase[i - 1]]
    assert [PHASES[p] for p in runs] == list(spec.phases[: len(runs)])


def test_run_expert_records_a_valid_episode_with_all_views():
    episode = run_expert("valve_operation", seed=2, image_size=16)
    episode.validate()
    assert set(episode.images) == set(VIEWS)
    assert episode.images["tactile"].shape == (len(episode), 16, 16, 3)
    labels = episode.camera_labels["oracle"]
    spec = get_task_spec("valve_operation")
    for t in (0, len(episode) // 2, len(episode) - 1):
        np.testing.assert_array_equal(labels[t], spec.oracle_labels(PHASES[episode.phase[t]]))
    assert episode.prompt == spec.prompt and episode.seed == 2


def _actions_until(name, hidden, last_phase):
    env = make_env(name, views=())
    env.reset(seed=11, options={"hidden_value": hidden})
    actions = []
    spec = env.task_spec
    stop = spec.phases.index(last_phase)
    while env.expert.index <= stop:
        action = env.expert_action()
        actions.append(action)
        env.step(action)
    return np.array(actions)


@pytest.mark.parametrize(
    ("name", "last_phase"),
    [
        ("battery_sorting", "lifting"),
        ("wire_selection", "adjusting"),
        ("valve_operation", "approaching"),
    ],
)
def test_expert_motion_before_the_decision_ignores_the_hidden_variable(name, last_phase):
    a = _actions_until(name, 0, last_phase)
    b = _actions_until(name, 1, last_phase)
    assert a.shape == b.shape
    # The wires rest on the rails with different contacts; the joint solver couples them to
    # the arm at the 1e-6 rad level, far below anything a camera could see.
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_motion_helpers():
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and 0.49 < min_jerk(0.5) < 0.51
    assert nearest_half_turn(3.0, 0.0) == pytest.approx(3.0 - np.pi)


def _closes(episode):
    """Frames at which the gripper label goes from open to closed."""
    gripper = episode.action[:, -1]
    return [t for t in range(1, len(episode)) if gripper[t] > 0.5 >= gripper[t - 1]]


@pytest.mark.parametrize("name", TASK_NAMES)
def test_a_settled_expert_stands_still_at_each_grasp_pose_before_it_closes(name):
    settle = 5
    plain = run_expert(name, seed=7, views=())
    env = make_env(name, views=(), grasp_settle=settle)
    settled = run_expert(name, seed=7, env=env.unwrapped, views=())
    env.close()
    assert all(settled.success.values()), settled.success
    grasping = PHASES.index("grasping")
    closes = [t for t in _closes(settled) if settled.phase[t] == grasping]
    assert closes and len(closes) == len([t for t in _closes(plain) if plain.phase[t] == grasping])
    for t in closes:
        # The joint targets stood still for the settle, the gripper open, before the close.
        still = settled.action[t - settle : t + 1, :6]
        np.testing.assert_allclose(still, still[-1:].repeat(len(still), 0), atol=1e-4)
        assert (settled.action[t - settle : t, -1] < 0.5).all()
    assert len(settled) > len(plain)


@pytest.mark.parametrize("settle", [-1, 2.5])
def test_a_settle_that_is_not_a_whole_number_of_steps_is_refused(settle):
    with pytest.raises(InvalidValueError, match=f"grasp_settle={settle}"):
        make_env("battery_sorting", views=(), grasp_settle=settle)
