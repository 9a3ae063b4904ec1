import json

import numpy as np
import pytest
from eval_fakes import SPEC, FakeEnv, FakePolicy

from selvla.core.constants import (
    INFO_GRASP_OFFSET,
    INFO_GRIPPER_CLOSED,
    INFO_GRIPPING,
    INFO_PLACES,
    INFO_WORLD_ORACLE_CAMERAS,
    INFO_WORLD_PHASE_INDEX,
    PHASES,
)
from selvla.core.errors import InvalidValueError
from selvla.eval.evaluator import Evaluator
from selvla.eval.report import grasps, summarize, summarize_task, to_markdown
from selvla.eval.rollout import RolloutConfig, TrialResult
from selvla.eval.wilson import wilson_interval


def _evaluator(tmp_path, **kw):
    config = RolloutConfig(
        **{
            "trials": 3,
            "image_size": 16,
            "views": ("wrist", "thermal"),
            "execute_steps": 2,
            "record_trials": 1,
            "timeline_trials": 2,
            **kw,
        }
    )
    return Evaluator(
        ("fake",), config, tmp_path, progress=False, make_env=FakeEnv, task_spec=lambda t: SPEC
    )


def test_eval_on_short_episodes_writes_its_files(tmp_path):
    policy = FakePolicy()
    results = _evaluator(tmp_path).run(policy)
    task = results["tasks"]["fake"]
    assert task["trials"] == 3 and task["seeds"] == [100000, 100001, 100002]
    assert all(e["steps"] == 6 for e in task["episodes"])
    # 6 steps / 2 executed per chunk = 3 chunks per episode, one env → 9 policy calls
    assert policy.calls == 9
    assert task["subtasks"]["second"]["successes"] == 0
    expected_first = sum(np.random.default_rng(s).integers(0, 255) > 127 for s in task["seeds"])
    assert task["subtasks"]["first"]["successes"] == expected_first
    for name in ("results.json", "results.md", "timeline_fake.png", "timelines_fake.npz"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / f"video_fake_{task['seeds'][0]}.mp4").stat().st_size > 0
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["tasks"]["fake"]["router"]["steps"] == 18  # every trial scores: 3 x 6 steps
    with np.load(tmp_path / "timelines_fake.npz") as logged:  # the 2 plotted trials only
        assert sorted(logged) == sorted(f"{k}_{s}" for k in ("weights", "oracle", "phase")
                                        for s in task["seeds"][:2])  # fmt: skip
    # logged after each step t = 1..6, thermal while t < 3: argmax (thermal) right 2 of 6
    assert saved["tasks"]["fake"]["router"]["top1_in_oracle"] == pytest.approx(1 / 3)
    assert "| fake | first |" in (tmp_path / "results.md").read_text()
    # each episode's progress is its maximum over the steps; every episode failed 'second'
    assert [e["progress"] for e in task["episodes"]] == [{"steps_taken": 6.0}] * 3
    markdown = (tmp_path / "results.md").read_text()
    assert "| fake: failed episode | sub-tasks missed | steps_taken |" in markdown
    assert all(f"| {seed} |" in markdown for seed in task["seeds"])
    assert markdown.count(" | 6.00 |") == 3


def test_parallel_slots_reset_with_their_own_seeds(tmp_path):
    import gymnasium as gym

    from selvla.eval import rollout

    # Two in-process envs, five trials: slots are refilled as episodes end.
    original = rollout.make_vector_env

    def sync(task, config, num_envs, make_env):
        import functools

        factory = functools.partial(make_env, task, image_size=16, views=config.views)
        return gym.vector.SyncVectorEnv(
            [factory] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED
        )

    rollout.make_vector_env = sync
    try:
        results = _evaluator(tmp_path, trials=5, num_envs=2).run(FakePolicy())
    finally:
        rollout.make_vector_env = original
    task = results["tasks"]["fake"]
    assert task["seeds"] == list(range(100000, 100005))
    expected = [np.random.default_rng(s).integers(0, 255) > 127 for s in task["seeds"]]
    assert [e["subtask_success"]["first"] for e in task["episodes"]] == expected


def test_wilson_interval_matches_known_values():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    for n in range(1, 201):  # the rate is always inside its own interval, exactly at 0/n, n/n
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
        low, high = wilson_interval(n // 3, n)
        assert low <= n // 3 / n <= high
    with pytest.raises(InvalidValueError):
        wilson_interval(3, 2)


def test_chain_is_the_long_horizon_curve():
    def ep(a, b):
        empty = np.zeros((0, 3), np.float32)
        return TrialResult(0, {"a": a, "b": b}, 1, empty, empty, np.zeros(0, np.int64))

    summary = summarize_task("t", ("a", "b"), [ep(True, True), ep(True, False), ep(False, True)])
    assert [c["successes"] for c in summary["chain"]] == [2, 1]
    assert summary["subtasks"]["b"]["successes"] == 2
    assert summary["task_success"]["successes"] == 1
    assert summary["average"] == pytest.approx(2 / 3)
    with pytest.raises(InvalidValueError, match=r"reports sub-tasks \['a', 'b'\], not \['c'\]"):
        summarize_task("t", ("a", "c"), [ep(True, True)])


def test_failed_episodes_are_counted_by_the_phase_they_ended_in():
    def ep(success, phases):
        empty = np.zeros((len(phases), 3), np.float32)
        phase = np.array([PHASES.index(p) for p in phases], np.int64)
        return TrialResult(0, {"a": success}, len(phases), empty, empty, phase)

    episodes = [
        ep(True, ["approaching", "rotating"]),  # succeeded: not counted
        ep(False, ["approaching", "rotating"]),
        ep(False, ["rotating", "pressing"]),
        ep(False, ["approaching", "adjusting", "rotating"]),
        ep(False, []),
    ]
    summary = summarize_task("t", ("a",), episodes)
    assert summary["failed_in"] == {"rotating": 2, "pressing": 1, "no steps": 1}
    assert list(summary["failed_in"]) == ["rotating", "pressing", "no steps"]
    assert [e["final_phase"] for e in summary["episodes"]] == [
        "rotating", "rotating", "pressing", "rotating", None
    ]  # fmt: skip
    markdown = to_markdown(summarize({"t": summary}))
    assert "| t | rotating 2, pressing 1, no steps 1 |" in markdown


def test_bad_rollout_values_are_named():
    with pytest.raises(InvalidValueError, match="trials=0"):
        RolloutConfig(trials=0)


def test_grasps_count_closes_in_the_grasping_phase_and_whether_they_held():
    def ep(success, steps):
        """`steps`: (phase, gripper closed, gripping) per step."""
        empty = np.zeros((len(steps), 3), np.float32)
        phase = np.array([PHASES.index(p) for p, _, _ in steps], np.int64)
        return TrialResult(
            0, {"a": success}, len(steps), empty, empty, phase,
            gripper_closed=np.array([c for _, c, _ in steps], bool),
            gripping=np.array([g for _, _, g in steps], bool),
        )  # fmt: skip

    missed_then_held = ep(False, [
        ("adjusting", False, False),
        ("grasping", True, False), ("lifting", True, False),  # closed on nothing
        ("releasing", False, False),
        ("grasping", True, False), ("lifting", True, True),  # held from its second step
        ("transporting", True, True),
    ])  # fmt: skip
    press = ep(True, [("lifting", False, False), ("transporting", True, False)])  # not a grasp
    assert [g.held for g in grasps(missed_then_held)] == [False, True] and grasps(press) == []
    assert grasps(missed_then_held)[0].offset is None  # the env reported no offsets
    summary = summarize_task("t", ("a",), [missed_then_held, press])
    counts = {k: v for k, v in summary["grasps"].items() if k != "median_offset"}
    assert counts == {
        "attempts": 2, "missed": 1, "episodes_with_a_miss": 1,
        "failed_episodes": 1, "failed_with_a_miss": 1,
    }  # fmt: skip
    assert summary["grasps"]["median_offset"]["missed"]["n"] == 0
    assert "| t | 1 / 2 | 1 / 1 |" in to_markdown(summarize({"t": summary}))
    no_gripper = summarize_task("t", ("a",), [ep(True, [])])
    assert no_gripper["grasps"] is None


def test_each_grasp_keeps_where_its_close_began_and_the_summary_takes_medians():
    steps = ["adjusting", "grasping", "lifting", "releasing", "grasping", "lifting"]
    closed = np.array([False, True, True, False, True, True])
    gripping = np.array([False, False, False, False, False, True])
    offset = np.zeros((6, 4))
    offset[1] = [-12.0, 9.0, 30.0, -4.0]  # the first close: beside and above, yawed
    offset[4] = [2.0, -1.0, -2.0, 1.0]  # the second: on target
    phase = np.array([PHASES.index(p) for p in steps])
    empty = np.zeros((6, 3))
    episodes = [
        TrialResult(
            seed, {"a": False}, 6, empty, empty, phase, gripper_closed=closed,
            gripping=gripping, grasp_offset=offset * scale,
        )
        for seed, scale in ((0, 1.0), (1, 3.0))
    ]  # fmt: skip
    first, second = grasps(episodes[0])
    assert not first.held and second.held
    assert first.offset == {"along_mm": -12.0, "across_mm": 9.0, "up_mm": 30.0, "yaw_deg": -4.0}
    summary = summarize_task("t", ("a",), episodes)
    missed = summary["grasps"]["median_offset"]["missed"]
    # magnitudes along, across and yaw; up keeps its sign: medians of (x1, x3)
    assert missed == {"n": 2, "along_mm": 24.0, "across_mm": 18.0, "up_mm": 60.0, "yaw_deg": 8.0}
    assert summary["grasps"]["median_offset"]["held"]["up_mm"] == -4.0
    assert summary["episodes"][1]["grasps"][0]["offset"]["along_mm"] == -36.0
    markdown = to_markdown(summarize({"t": summary}))
    assert "| t | missed | 2 | 24.0 | 18.0 | 60.0 | 8.0 |" in markdown
    assert "| t | held | 2 | 4.0 | 2.0 | -4.0 | 2.0 |" in markdown


class GraspingEnv(FakeEnv):
    """FakeEnv that reports its gripper: world phase `grasping` from step 3 on, the gripper
    closed from then, holding nothing, the tool t mm along the grasp's closing axis."""

    def _info(self):
        closing = self.t >= 3
        return {
            **super()._info(),
            INFO_WORLD_PHASE_INDEX: PHASES.index("grasping") if closing else 0,
            INFO_WORLD_ORACLE_CAMERAS: np.zeros(3, np.float32),
            INFO_GRIPPER_CLOSED: closing,
            INFO_GRIPPING: False,
            INFO_GRASP_OFFSET: np.array([float(self.t), 0.0, 0.0, 0.0]),
        }


def _two_quiet_trials(tmp_path, make_env):
    """An evaluator of two trials of `make_env`'s fake task, without videos or timelines."""
    config = RolloutConfig(
        trials=2, image_size=16, views=("wrist", "thermal"), record_trials=0, timeline_trials=0
    )
    return Evaluator(
        ("fake",), config, tmp_path, progress=False, make_env=make_env, task_spec=lambda t: SPEC
    )


def test_the_closed_loop_logs_the_grasp_offset_the_env_reports(tmp_path):
    task = _two_quiet_trials(tmp_path, GraspingEnv).run(FakePolicy())["tasks"]["fake"]
    assert task["grasps"]["attempts"] == task["grasps"]["missed"] == 2
    assert task["grasps"]["median_offset"]["missed"]["along_mm"] == 3.0  # logged after step 3
    assert [e["grasps"] for e in task["episodes"]] == [
        [{"held": False, "offset": {"along_mm": 3.0, "across_mm": 0.0, "up_mm": 0.0,
                                    "yaw_deg": 0.0}}]
    ] * 2  # fmt: skip


class PlacingEnv(FakeEnv):
    """FakeEnv whose second sub-task's object is held until the last step, where it lies in
    the other object's destination."""

    def _info(self):
        last = self.t >= self.length
        second = "other_target" if last else "held"
        return {**super()._info(), INFO_PLACES: {"first": "target", "second": second}}


def test_the_closed_loop_keeps_where_each_object_ended(tmp_path):
    results = _two_quiet_trials(tmp_path, PlacingEnv).run(FakePolicy())
    task = results["tasks"]["fake"]
    assert [e["places"] for e in task["episodes"]] == [
        {"first": "target", "second": "other_target"}
    ] * 2
    # "second" never succeeds in the fake; "first" only where the policy moved the arm up.
    assert task["missed_places"]["second"] == {
        "target": 0, "other_target": 2, "held": 0, "elsewhere": 0
    }  # fmt: skip
    assert "| fake | second | other_target 2 |" in to_markdown(results)


def test_missed_places_count_only_the_episodes_that_missed_the_sub_task():
    empty = np.zeros((0, 3), np.float32)

    def ep(success, places):
        return TrialResult(0, {"a": success}, 1, empty, empty, np.zeros(0, np.int64), places=places)

    episodes = [ep(True, {"a": "target"}), ep(False, {"a": "held"}), ep(False, {"a": "held"})]
    summary = summarize_task("t", ("a",), [*episodes, ep(False, {"a": "elsewhere"})])
    assert summary["missed_places"] == {
        "a": {"target": 0, "other_target": 0, "held": 2, "elsewhere": 1}
    }
    assert summarize_task("t", ("a",), [ep(False, {})])["missed_places"] == {}
