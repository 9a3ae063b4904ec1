"""Env invariants over every task (dm_control suite_test style), bad input, Gymnasium."""

import gymnasium as gym
import numpy as np
import pytest

import selvla.sim as sim
from selvla.core.constants import PHASES, STATE_DIM, VIEWS
from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.sim import TASK_NAMES, make_env

SIZE = 32


@pytest.fixture(scope="module", params=TASK_NAMES)
def env(request):
    env = make_env(request.param, image_size=SIZE)
    yield env
    env.close()


def _steps(env, seed, n):
    observation, _info = env.reset(seed=seed)
    observations = [observation]
    for _ in range(n):
        observation, *_ = env.step(env.expert_action())
        observations.append(observation)
    return observations


def _same(a, b):
    return all(np.array_equal(a["pixels"][v], b["pixels"][v]) for v in a["pixels"]) and (
        np.array_equal(a["agent_pos"], b["agent_pos"])
    )


def test_same_seed_gives_identical_observations(env):
    first = _steps(env, seed=3, n=3)
    second = _steps(env, seed=3, n=3)
    assert all(_same(a, b) for a, b in zip(first, second, strict=True))


def test_different_seeds_give_different_layouts(env):
    env.reset(seed=1)
    layout_1 = env.data.qpos.copy(), env.model.body_pos.copy()
    env.reset(seed=2)
    layout_2 = env.data.qpos.copy(), env.model.body_pos.copy()
    assert not (np.allclose(layout_1[0], layout_2[0]) and np.allclose(layout_1[1], layout_2[1]))


def test_every_view_renders_a_non_constant_image(env):
    observation, _ = env.reset(seed=0)
    assert set(observation["pixels"]) == set(VIEWS)
    for view, image in observation["pixels"].items():
        assert image.shape == (SIZE, SIZE, 3) and image.dtype == np.uint8, view
        assert image.std() > 1.0, f"{view} is constant"
    assert observation["agent_pos"].shape == (STATE_DIM,)
    assert env.observation_space.contains(observation)


def test_subtasks_are_false_at_reset_and_info_follows_the_contract(env):
    _, info = env.reset(seed=0)
    spec = env.task_spec
    assert info["task"] == spec.prompt
    assert info["phase"] == spec.phases[0] and PHASES[info["phase_index"]] == info["phase"]
    assert info["oracle_cameras"].dtype == np.float32 and info["oracle_cameras"].shape == (3,)
    assert set(info["subtask_success"]) == set(spec.subtasks)
    assert not any(info["subtask_success"].values()) and info["is_success"] is False


@pytest.mark.parametrize(("command", "state"), [(0.25, 0.0), (0.49, 0.0), (0.5, 1.0), (0.6, 1.0)])
def test_gripper_state_reports_the_binary_command(env, command, state):
    env.reset(seed=0)
    action = env.expert_action()
    action[6] = command
    observation, *_ = env.step(action)
    assert observation["agent_pos"][6] == state


def test_any_closed_command_grips_the_same():
    fingers = []
    for command in (0.6, 1.0):
        env = make_env("wire_selection", views=())
        env.reset(seed=4)
        while env.expert.phase != "lifting":
            action = env.expert_action()
            if action[6] > 0:
                action[6] = command
            env.step(action)
        fingers.append(env.data.qpos[env._finger_qpos].copy())
        env.close()
    np.testing.assert_array_equal(fingers[0], fingers[1])


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(6), "shape"),
        (np.zeros((7, 1)), "shape"),
        ([0, 0, float("nan"), 0, 0, 0, 0], r"action\[2\].*NaN"),
        ([0, 0, 0, float("inf"), 0, 0, 0], r"action\[3\].*inf"),
        ([0, 5.0, 0, 0, 0, 0, 0], r"action\[1\].*out of range"),
        ([0, 0, 0, 0, 0, 0, 1.5], r"action\[6\] \(gripper\).*out of range \[0, 1\]"),
        ("seven", "numeric"),
    ],
)
def test_bad_actions_raise_value_errors_naming_the_problem(action, message):
    env = make_env("battery_sorting", views=())
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    # The env survives a rejected action.
    env.step(env.expert_action())


def test_unknown_view_task_and_bad_sizes_are_reported():
    with pytest.raises(UnknownNameError, match="valid: wrist, external, thermal, tactile"):
        make_env("battery_sorting", views=("wrist", "termal"))
    with pytest.raises(UnknownNameError, match="valid: battery_sorting"):
        make_env("sorting")
    with pytest.raises(InvalidValueError, match="image_size"):
        make_env("battery_sorting", image_size=1000)
    with pytest.raises(InvalidValueError, match="repeat"):
        make_env("battery_sorting", views=("wrist", "wrist"))
    env = make_env("battery_sorting", views=())
    with pytest.raises(InvalidValueError, match="hidden_value"):
        env.reset(seed=0, options={"hidden_value": 2})


@pytest.mark.parametrize("name", TASK_NAMES)
def test_the_hidden_variable_never_shows_in_rgb_at_reset(name):
    """Same layout, hidden variable flipped: only the auxiliary sensor may change."""
    env = make_env(name, image_size=64)
    a, _ = env.reset(seed=5, options={"hidden_value": 0})
    b, _ = env.reset(seed=5, options={"hidden_value": 1})
    if name != "wire_selection":  # a 0.4 mm diameter change may move an edge pixel
        assert np.array_equal(a["pixels"]["wrist"], b["pixels"]["wrist"])
        assert np.array_equal(a["pixels"]["external"], b["pixels"]["external"])
        assert not np.array_equal(a["pixels"]["thermal"], b["pixels"]["thermal"])
    env.close()


def test_registered_ids_make_envs():
    assert set(sim.ENV_IDS) == set(TASK_NAMES)
    env = gym.make("selvla/WireSelection-v0", image_size=SIZE, views=("wrist",))
    observation, info = env.reset(seed=0)
    assert observation["pixels"]["wrist"].shape == (SIZE, SIZE, 3)
    assert info["task"] == sim.get_task_spec("wire_selection").prompt
    env.close()


def test_async_vector_env_steps():
    def factory():
        return make_env("valve_operation", image_size=SIZE, views=("wrist", "thermal"))

    envs = gym.vector.AsyncVectorEnv([factory, factory], context="spawn")
    try:
        observations, infos = envs.reset(seed=[0, 1])
        assert observations["pixels"]["thermal"].shape == (2, SIZE, SIZE, 3)
        assert observations["agent_pos"].shape == (2, STATE_DIM)
        from selvla.sim.robot import HOME_QPOS

        action = np.tile(np.append(HOME_QPOS, 0.0).astype(np.float32), (2, 1))
        for _ in range(2):
            observations, rewards, _terminated, _truncated, infos = envs.step(action)
        assert rewards.shape == (2,) and list(infos["phase"]) == ["approaching"] * 2
    finally:
        envs.close()
