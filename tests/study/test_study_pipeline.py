"""The study's stage pipeline at toy scale: a folder keeps the settings it was made with, the
open-loop probe scores a trained preset on unseen layouts, and a stage runs once across
processes."""

import fcntl

import pytest
import torch

from selvla.core.errors import InvalidValueError
from selvla.data.reader import DatasetReader
from selvla.eval.offline import HELDOUT_SEED_START
from selvla.study.pipeline import Pipeline, PipelineConfig

torch.set_num_threads(1)


def test_a_folder_made_with_other_settings_is_refused(tmp_path):
    common = dict(tasks=("battery_sorting",), image_size=32, presets=("rgb_only",))
    common |= dict(train_overrides={"size": "tiny"}, root=tmp_path)
    Pipeline(PipelineConfig(episodes_per_task=1, **common)).claim()
    with pytest.raises(InvalidValueError, match="episodes_per_task"):
        Pipeline(PipelineConfig(episodes_per_task=2, **common)).claim()


def test_open_loop_probe_scores_a_preset_on_unseen_layouts(tmp_path):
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
