"""`selvla demo` end to end at toy scale: one demonstration, two training steps, two short trials
(two envs on a two-core machine). Checks the wiring and the report, not the policy's quality (the
demo itself does that)."""

import json
import os
import time

import pytest
import torch

from selvla.core.errors import InvalidValueError
from selvla.demo import main

torch.set_num_threads(1)

TOY = ["--tasks", "battery_sorting", "--episodes", "1", "--steps", "2", "--batch-size", "4"]
TOY += ["--trials", "2", "--size", "tiny", "--image-size", "32", "--max-steps", "6"]
TOY += ["--no-progress"]


def test_demo_writes_its_report_and_resumes(tmp_path):
    out = tmp_path / "demo_out"
    started = time.time() - 100  # `make demo` started installing 100 s ago
    results = tmp_path / "results" / "demo.json"
    assert (
        main(["--out", str(out), *TOY, "--results", str(results), "--started-at", str(started)])
        == 0
    )
    numbers = json.loads(results.read_text())
    task = numbers["tasks"]["battery_sorting"]
    assert numbers["average"] == task["average"] == sum(task["subtasks"].values()) / 2
    assert task["trials"] == 2 and numbers["seconds"] >= 100
    assert numbers["config"]["workers"] == (
        os.cpu_count() or 1
    )  # collected and evaluated on every core
    assert set(numbers["stage_seconds"]) == {
        "collect",
        "train_router_wrist_prompt",
        "eval_router_wrist_prompt_battery_sorting",
    }
    assert numbers["config"]["episodes_per_task"] == 1 and "commit" in numbers["_meta"]
    report = (out / "report.md").read_text()
    assert "Sub-task success" in report and "normal_battery_on_conveyor" in report
    assert (out / "timeline_battery_sorting.png").stat().st_size > 0
    assert (out / "video_battery_sorting_100000.mp4").stat().st_size > 0
    stages = sorted(p.stem for p in (out / "stages").glob("*.json"))
    assert stages == [
        "collect",
        "eval_router_wrist_prompt_battery_sorting",
        "train_router_wrist_prompt",
    ]
    before = {p: p.stat().st_mtime_ns for p in (out / "stages").glob("*.json")}
    assert main(["--out", str(out), *TOY]) == 0  # every stage is done: nothing reruns
    assert before == {p: p.stat().st_mtime_ns for p in (out / "stages").glob("*.json")}


def test_a_start_time_in_the_future_is_refused(tmp_path):
    with pytest.raises(InvalidValueError, match="--started-at"):
        main(["--out", str(tmp_path / "d"), *TOY, "--started-at", str(time.time() + 3600)])
    assert not (tmp_path / "d").exists()


def test_image_size_that_the_model_cannot_read_is_refused_before_work(tmp_path):
    with pytest.raises(InvalidValueError, match="reads 32 px images"):
        main(["--out", str(tmp_path / "d"), *TOY[:-5], "--image-size", "64"])
    assert not (tmp_path / "d").exists()
