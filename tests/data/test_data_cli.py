"""`selvla data info|view` and `selvla collect` through the real command line."""

import json
import sys
import types

import numpy as np
import pytest

from selvla.cli import main
from selvla.data import DatasetReader, collect_cli, layout, video
from synthetic import make_episode


def test_data_info(dataset_root, capsys):
    assert main(["data", "info", str(dataset_root)]) == 0
    out = capsys.readouterr().out
    assert "episodes     3" in out and "frames       40" in out
    assert "wrist 16×16 h264" in out and "label srcs   oracle" in out
    assert "battery_sorting      2 episodes       27 frames" in out
    assert main(["data", "info", str(dataset_root), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["tasks"]["wire_selection"] == {"episodes": 1, "frames": 13}


def test_data_view_renders_every_frame(dataset_root, tmp_path, capsys):
    out = tmp_path / "ep.mp4"
    assert main(["data", "view", str(dataset_root), "--episode", "2", "--out", str(out)]) == 0
    frames = video.decode(out, 15)
    assert len(frames) == 13
    # Tiles of 128 px for 4 views over a caption, the phase strip and 3 label strips.
    assert frames.shape[2] == 512 and frames.shape[1] > 128 + 4 * 10


def test_bad_path_is_one_line_error(tmp_path, capsys):
    assert main(["data", "info", str(tmp_path)]) == 2
    assert "not a LeRobot dataset" in capsys.readouterr().err
    assert main(["data", "view", str(tmp_path), "--episode", "0", "--out", "x.mp4"]) == 2


@pytest.fixture
def fake_sim(monkeypatch):
    """`selvla.sim` replaced by a fast expert that fails seed 1 of every task."""
    module = types.ModuleType("selvla.sim")
    module.TASK_NAMES = ("battery_sorting", "wire_selection", "valve_operation")
    calls = []

    def run_expert(task, seed, image_size=64, views=(), action_noise=0.0):
        calls.append((task, seed))
        episode = make_episode(5 + seed, seed, task, size=image_size)
        episode.images = {v: episode.images[v] for v in views}
        episode.success = {"sub": seed != 1}
        return episode

    class FakeExpert:
        """`SimExpert`'s interface over the fake `run_expert` (looked up per call, so a test
        may swap it)."""

        def __call__(self, task, seed, image_size=64, views=(), action_noise=0.0, **_options):
            return module.run_expert(
                task, seed, image_size=image_size, views=views, action_noise=action_noise
            )

        def close(self):
            pass

    module.run_expert = run_expert
    monkeypatch.setitem(sys.modules, "selvla.sim", module)
    monkeypatch.setattr(collect_cli, "SimExpert", FakeExpert)
    return calls


def test_collect_all_tasks_skips_failed_seeds(tmp_path, fake_sim, capsys):
    out = tmp_path / "ds"
    argv = ["collect", "--task", "all", "--episodes", "2", "--out", str(out), "--image-size",
            "16", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert "6 episodes" in capsys.readouterr().out
    reader = DatasetReader(out)
    assert [e.task_name for e in reader.episodes] == [
        "battery_sorting", "battery_sorting", "wire_selection", "wire_selection",
        "valve_operation", "valve_operation",
    ]  # fmt: skip
    assert [e.seed for e in reader.episodes] == [0, 2] * 3
    assert [e.length for e in reader.episodes] == [5, 7] * 3
    assert reader.collection["plan"]["episodes_per_task"] == 2

    assert main(argv) == 0  # a rerun of a finished collection does nothing
    assert "already complete" in capsys.readouterr().out
    assert main([*argv[:4], "3", *argv[5:]]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main([*argv[:4], "1", *argv[5:], "--overwrite"]) == 0
    assert len(DatasetReader(out).episodes) == 3


def test_collection_recorded_before_the_size_limits_existed_is_complete(tmp_path, fake_sim, capsys):
    out = tmp_path / "ds"
    argv = ["collect", "--task", "wire_selection", "--episodes", "1", "--out", str(out),
            "--image-size", "16", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    recorded = json.loads((out / layout.COLLECTION_PATH).read_text())
    for name in ("data_files_size_in_mb", "video_files_size_in_mb", "chunks_size"):
        del recorded["config"][name]
    (out / layout.COLLECTION_PATH).write_text(json.dumps(recorded))
    capsys.readouterr()
    assert main(argv) == 0
    assert "already complete" in capsys.readouterr().out


def test_collect_resumes_after_an_interruption(tmp_path, fake_sim, monkeypatch):
    out = tmp_path / "ds"
    argv = ["collect", "--task", "wire_selection", "--episodes", "3", "--out", str(out),
            "--image-size", "16", "--views", "wrist", "tactile", "--no-progress"]  # fmt: skip
    sim = sys.modules["selvla.sim"]
    original = sim.run_expert

    def interrupted(task, seed, **kwargs):
        if seed == 3:
            raise KeyboardInterrupt
        return original(task, seed, **kwargs)

    monkeypatch.setattr(sim, "run_expert", interrupted)
    assert main(argv) == 130
    fake_sim.clear()
    monkeypatch.setattr(sim, "run_expert", original)
    assert main(argv) == 0
    assert fake_sim == [("wire_selection", 3)]  # seeds 0-2 are not rerun
    reader = DatasetReader(out)
    assert [e.seed for e in reader.episodes] == [0, 2, 3]
    assert reader.views == ("wrist", "tactile")
    expected = original("wire_selection", 2, image_size=16, views=("wrist",))
    np.testing.assert_array_equal(reader.column("observation.state", 1), expected.state)


def test_collect_bad_arguments(tmp_path, fake_sim, capsys):
    assert main(["collect", "--task", "batery_sorting", "--out", str(tmp_path / "x")]) == 2
    assert "did you mean 'battery_sorting'" in capsys.readouterr().err
    assert main(["collect", "--task", "all", "--episodes", "0", "--out", str(tmp_path)]) == 2
    assert "episodes per task must be ≥ 1" in capsys.readouterr().err


def test_data_merge_joins_datasets_in_order(dataset_root, tmp_path, capsys):
    out = tmp_path / "merged"
    argv = ["data", "merge", str(dataset_root), str(dataset_root), "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    assert "6 episodes from 2 datasets" in capsys.readouterr().out
    merged = DatasetReader(out, cache_dir=None)
    assert [e.length for e in merged.episodes] == [20, 7, 13] * 2
    assert merged.views == DatasetReader(dataset_root, cache_dir=None).views


@pytest.mark.parametrize(
    ("options", "noise", "noise_tasks"),
    [
        ([], 0.05, ["battery_sorting", "valve_operation"]),  # the default: per-task DART
        (["--noise-tasks", "all"], 0.05, None),
        (["--noise-tasks", "wire_selection"], 0.05, ["wire_selection"]),
        (["--action-noise", "0"], 0.0, None),
        (["--early-close", "0.5"], 0.0, None),  # one perturbation per collection
    ],
)  # fmt: skip
def test_collect_puts_dart_noise_on_the_default_tasks(
    tmp_path, fake_sim, options, noise, noise_tasks
):
    out = tmp_path / "ds"
    argv = ["collect", "--task", "all", "--episodes", "1", "--out", str(out), "--image-size",
            "16", "--no-progress", *options]  # fmt: skip
    assert main(argv) == 0
    plan = DatasetReader(out).collection["plan"]
    assert (plan["action_noise"], plan.get("noise_tasks")) == (noise, noise_tasks)
    assert DatasetReader(out).collection["config"]["codec"] == "h264-lossless"


def test_collect_of_one_task_gets_the_noise_only_if_it_is_a_noise_task(tmp_path, fake_sim, capsys):
    for task, noise in (("wire_selection", 0.0), ("valve_operation", 0.05)):
        out = tmp_path / task
        argv = ["collect", "--task", task, "--episodes", "1", "--out", str(out), "--image-size",
                "16", "--no-progress"]  # fmt: skip
        assert main(argv) == 0
        plan = DatasetReader(out).collection["plan"]
        assert (plan["action_noise"], plan.get("noise_tasks")) == (noise, None)
        assert ("DART σ 0.05 on valve_operation" in capsys.readouterr().out) == bool(noise)


def test_collect_refuses_an_unknown_noise_task(tmp_path, fake_sim, capsys):
    argv = ["collect", "--task", "all", "--out", str(tmp_path / "x"), "--noise-tasks", "valve"]
    assert main(argv) == 2
    assert "unknown noise task 'valve'" in capsys.readouterr().err
