"""`selvla demo` end to end at toy scale: one demonstration, two training steps, one short
trial. Checks the wiring and the report, not the policy's quality (the demo itself does that)."""

import pytest
import torch

from selvla.core.errors import InvalidValueError
from selvla.demo import main

torch.set_num_threads(1)

TOY = ["--tasks", "battery_sorting", "--episodes", "1", "--steps", "2", "--batch-size", "4"]
TOY += ["--trials", "1", "--size", "tiny", "--image-size", "32", "--max-steps", "6"]
TOY += ["--no-progress"]


def test_demo_writes_its_report_and_resumes(tmp_path):
    out = tmp_path / "demo_out"
    assert main(["--out", str(out), *TOY]) == 0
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


def test_image_size_that_the_model_cannot_read_is_refused_before_work(tmp_path):
    with pytest.raises(InvalidValueError, match="reads 32 px images"):
        main(["--out", str(tmp_path / "d"), *TOY[:-5], "--image-size", "64"])
    assert not (tmp_path / "d").exists()


def test_a_folder_made_with_other_settings_is_refused(tmp_path):
    from selvla.eval.pipeline import Pipeline, PipelineConfig

    common = dict(tasks=("battery_sorting",), image_size=32, presets=("rgb_only",))
    common |= dict(train_overrides={"size": "tiny"}, root=tmp_path)
    Pipeline(PipelineConfig(episodes_per_task=1, **common)).claim()
    with pytest.raises(InvalidValueError, match="episodes_per_task"):
        Pipeline(PipelineConfig(episodes_per_task=2, **common)).claim()


def test_open_loop_probe_scores_a_preset_on_unseen_layouts(tmp_path):
    from selvla.data.reader import DatasetReader
    from selvla.eval.offline import HELDOUT_SEED_START
    from selvla.eval.pipeline import Pipeline, PipelineConfig

    train = {"size": "tiny", "steps": 2, "batch_size": 4, "warmup_steps": 0}
    pipeline = Pipeline(
        PipelineConfig(
            root=tmp_path,
            tasks=("battery_sorting",),
            episodes_per_task=1,
            image_size=32,
            presets=("rgb_only",),
            train_overrides=train,
            progress=False,
        )
    )
    pipeline.collect()
    pipeline.collect_heldout(episodes_per_task=1)
    pipeline.train("rgb_only")
    result = pipeline.offline("rgb_only")["result"]
    seeds = [e.seed for e in DatasetReader(pipeline.heldout).episodes]
    assert seeds == [HELDOUT_SEED_START]
    phases = result["tasks"]["battery_sorting"]["phases"]
    assert {"approaching", "grasping", "placing"} <= set(phases)
    assert sum(p["frames"] for p in phases.values()) == result["frames"] > 0


def test_a_stage_running_in_another_process_is_refused_then_runs_once(tmp_path):
    import fcntl

    from selvla.eval.pipeline import Pipeline, PipelineConfig

    config = PipelineConfig(
        root=tmp_path,
        tasks=("battery_sorting",),
        episodes_per_task=1,
        image_size=32,
        presets=("rgb_only",),
        train_overrides={"size": "tiny"},
    )
    pipeline = Pipeline(config)
    calls = []
    (tmp_path / "stages").mkdir()
    with open(tmp_path / "stages" / "work.lock", "w") as other:  # another process's lock
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(InvalidValueError, match="running in another process"):
            pipeline.stage("work", lambda: calls.append(1))
    assert calls == []
    record = pipeline.stage("work", lambda: calls.append(1) or {"done": True})
    assert record["result"] == {"done": True} and "commit" in record
    assert pipeline.stage("work", lambda: calls.append(1))["skipped"] and calls == [1]
    span = pipeline.wall_clock()
    assert span["end"] == record["finished"]
    assert span["seconds"] == pytest.approx(record["seconds"], abs=1e-6)
