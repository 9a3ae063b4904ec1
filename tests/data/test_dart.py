"""DART-style collection: the env executes the perturbed action, the episode records the
expert's clean one, and the plan remembers the noise."""

import json
from dataclasses import replace

import numpy as np
import pytest

from selvla.core.constants import GRIPPER
from selvla.core.errors import DatasetError, InvalidValueError
from selvla.data import layout
from selvla.data.collect import CollectPlan, collect, noise_among
from selvla.data.reader import DatasetReader
from selvla.data.sim_expert import SimExpert
from selvla.data.writer import WriterConfig
from selvla.sim import JointNoise, make_env, run_expert
from selvla.sim.early_close import HOLD_STEPS
from synthetic import make_episode

SCALE = np.array([0.7, 0.2, 0.2, 0.01, 0.3, 0.7])


def test_dart_labels_are_the_clean_expert_actions(monkeypatch):
    env = make_env("battery_sorting", views=(), max_steps=30).unwrapped
    clean, executed = [], []
    expert_action, step = env.expert_action, env.step

    def recording_expert_action():
        clean.append(expert_action())
        return clean[-1]

    def recording_step(action):
        executed.append(np.array(action))
        return step(action)

    monkeypatch.setattr(env, "expert_action", recording_expert_action)
    monkeypatch.setattr(env, "step", recording_step)
    noise = JointNoise(0.05, SCALE, np.random.default_rng(0))
    episode = run_expert("battery_sorting", 4, env=env, action_noise=noise)

    assert np.array_equal(episode.action, np.stack(clean).astype(np.float32))
    executed_arm = np.stack(executed)[:, :6]
    assert np.all(np.abs(executed_arm - episode.action[:, :6]).max(axis=1) > 0)
    assert np.array_equal(np.stack(executed)[:, 6], episode.action[:, 6])
    # the noise moved the arm: the recorded states leave the clean demonstration's
    clean_states = run_expert("battery_sorting", 4, env=env).state
    assert not np.allclose(episode.state[5:], clean_states[5 : len(episode.state)], atol=1e-3)


def test_dart_noise_is_seeded_by_the_layout_seed(monkeypatch):
    expert = SimExpert()
    monkeypatch.setattr(expert, "joint_unit", lambda task: SCALE)  # skips 10 demonstrations
    try:
        first = expert("wire_selection", 2, views=(), action_noise=0.05)
        second = expert("wire_selection", 2, views=(), action_noise=0.05)
        other = expert("wire_selection", 2, views=(), action_noise=0.02)
    finally:
        expert.close()
    assert np.array_equal(first.state, second.state)
    assert not np.array_equal(first.state[: len(other.state)], other.state[: len(first.state)])


@pytest.mark.parametrize(
    ("option", "value"), [("action_noise", 0.05), ("early_close", 0.5), ("grasp_settle", 5)]
)
def test_a_collection_with_another_expert_option_is_another_plan(tmp_path, option, value):
    calls = []

    def expert(task, seed, image_size=64, views=(), **options):
        calls.append(options[option])
        episode = make_episode(6, seed, task, size=image_size)
        episode.images = {v: episode.images[v] for v in views}
        return episode

    config = WriterConfig(image_size=(16, 16), views=("wrist",))
    plan = CollectPlan(("battery_sorting",), 1, **{option: value})
    collect(tmp_path / "ds", plan, expert, config, progress=False)
    assert calls == [value]
    assert DatasetReader(tmp_path / "ds").collection["plan"][option] == value


def test_noise_tasks_get_the_noise_and_the_other_tasks_are_collected_clean(tmp_path):
    calls = []

    def expert(task, seed, image_size=64, views=(), **options):
        calls.append((task, options["action_noise"]))
        episode = make_episode(6, seed, task, size=image_size)
        episode.images = {v: episode.images[v] for v in views}
        return episode

    tasks = ("battery_sorting", "wire_selection", "valve_operation")
    plan = CollectPlan(
        tasks, 1, action_noise=0.05, noise_tasks=["valve_operation", "battery_sorting"]
    )
    config = WriterConfig(image_size=(16, 16), views=("wrist",))
    collect(tmp_path / "ds", plan, expert, config, progress=False)
    assert calls == [("battery_sorting", 0.05), ("wire_selection", 0.0), ("valve_operation", 0.05)]
    recorded = DatasetReader(tmp_path / "ds").collection["plan"]
    assert recorded["noise_tasks"] == ["valve_operation", "battery_sorting"]
    # the same plan finds its dataset finished; every task noisy is another plan
    assert collect(tmp_path / "ds", plan, expert, config, progress=False).already_complete
    with pytest.raises(DatasetError, match="another plan"):
        collect(tmp_path / "ds", replace(plan, noise_tasks=None), expert, config, progress=False)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"noise_tasks": ("wire_selection",)}, r"noise tasks \['wire_selection'\].*plan's tasks"),
        ({"noise_tasks": ()}, "noise tasks"),
        ({"noise_tasks": ("battery_sorting",), "action_noise": 0.0}, "action noise > 0"),
    ],
)
def test_noise_tasks_outside_the_plan_or_without_noise_are_refused(kwargs, match):
    with pytest.raises(InvalidValueError, match=match):
        CollectPlan(("battery_sorting",), 1, **{"action_noise": 0.05, **kwargs})


@pytest.mark.parametrize(
    ("tasks", "noise_tasks", "expected"),
    [
        (("battery_sorting", "wire_selection"), None, (0.05, None)),  # every task
        (("battery_sorting", "wire_selection"), ("battery_sorting",), (0.05, ("battery_sorting",))),
        (("battery_sorting",), ("battery_sorting", "valve_operation"), (0.05, None)),  # all run
        (("wire_selection",), ("battery_sorting", "valve_operation"), (0.0, None)),  # none run
    ],
)
def test_noise_among_keeps_the_noise_on_the_noise_tasks_collected(tasks, noise_tasks, expected):
    assert noise_among(tasks, 0.05, noise_tasks) == expected
    assert noise_among(tasks, 0.0, noise_tasks) == (0.0, None)
    action_noise, kept = expected
    CollectPlan(tasks, 1, action_noise=action_noise, noise_tasks=kept)  # a valid plan


def test_recovery_episodes_are_seeded_and_hold_a_closed_gripper_labelled_open():
    expert = SimExpert()
    try:
        first = expert("valve_operation", 1, views=(), early_close=1.0)
        again = expert("valve_operation", 1, views=(), early_close=1.0)
        clean = expert("valve_operation", 1, views=())
    finally:
        expert.close()
    assert np.array_equal(first.state, again.state)
    assert len(first) > len(clean)  # the hold and the way out take time

    # the closed gripper above the lever, labelled open (besides the releases of both)
    def labelled_open_while_closed(episode):
        return int(np.sum((episode.state[:, GRIPPER] >= 0.5) & (episode.action[:, GRIPPER] < 0.5)))

    assert labelled_open_while_closed(first) >= labelled_open_while_closed(clean) + HOLD_STEPS


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"early_close": 1.2}, r"\[0, 1\], got 1\.2"),
        ({"early_close": 0.5, "action_noise": 0.05}, "one perturbation"),
    ],
)
def test_a_bad_recovery_plan_is_refused(kwargs, match):
    with pytest.raises(InvalidValueError, match=match):
        CollectPlan(("battery_sorting",), 1, **kwargs)


def test_an_unfinished_collection_from_before_grasp_settle_resumes(tmp_path):
    seeds = []

    def expert(task, seed, image_size=64, views=(), **options):
        if seed == 1 and not seeds[1:]:
            seeds.append(seed)
            raise KeyboardInterrupt
        seeds.append(seed)
        episode = make_episode(6, seed, task, size=image_size)
        episode.images = {v: episode.images[v] for v in views}
        return episode

    config = WriterConfig(image_size=(16, 16), views=("wrist",))
    plan = CollectPlan(("battery_sorting",), 2)
    with pytest.raises(KeyboardInterrupt):
        collect(tmp_path / "ds", plan, expert, config, progress=False)
    progress_path = tmp_path / "ds" / layout.PROGRESS_FILE
    progress = json.loads(progress_path.read_text())
    del progress["state"]["plan"]["grasp_settle"]  # written before the setting existed
    progress_path.write_text(json.dumps(progress))
    collect(tmp_path / "ds", plan, expert, config, progress=False)
    assert [e.seed for e in DatasetReader(tmp_path / "ds").episodes] == [0, 1]


@pytest.mark.parametrize("settle", [-1, 2.5])
def test_a_grasp_settle_that_is_not_a_whole_number_of_steps_is_refused(settle):
    with pytest.raises(InvalidValueError, match="grasp settle must be a whole number"):
        CollectPlan(("battery_sorting",), 1, grasp_settle=settle)
