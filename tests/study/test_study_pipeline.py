"""The study's stage pipeline at toy scale: a folder keeps the settings it was made with, the
open-loop probe scores a trained preset on unseen layouts, a stage runs once across processes,
and a DAgger round trains on demonstrations and rollouts merged."""

import fcntl
import json

import numpy as np
import pytest

from selvla.core import strict_json
from selvla.core.errors import InvalidValueError
from selvla.data.collect import DART_TASKS
from selvla.data.fingerprint import fingerprint
from selvla.data.reader import DatasetReader
from selvla.eval.dagger import DAGGER_FIRST_SEED, DaggerExpert
from selvla.eval.offline import HELDOUT_SEED_START
from selvla.eval.rollout import VALIDATION_SEED_START
from selvla.sim.tasks import label_rule_id
from selvla.study import report, table1
from selvla.study.pipeline import Pipeline, PipelineConfig
from selvla.study.table1 import study_payload
from selvla.train.config import train_config


def test_a_folder_made_with_other_settings_is_refused(tmp_path):
    common = dict(tasks=("battery_sorting",), image_size=32, presets=("rgb_only",))
    common |= dict(train_overrides={"size": "tiny"}, root=tmp_path)
    Pipeline(PipelineConfig(episodes_per_task=1, **common)).claim()
    with pytest.raises(InvalidValueError, match="episodes_per_task"):
        Pipeline(PipelineConfig(episodes_per_task=2, **common)).claim()
    with pytest.raises(InvalidValueError, match=r"\(codec, eval_seed_start\)"):
        config = dict(episodes_per_task=1, codec="h264", eval_seed_start=VALIDATION_SEED_START)
        Pipeline(PipelineConfig(**config, **common)).claim()
    with pytest.raises(InvalidValueError, match="h264-lossles"):
        PipelineConfig(episodes_per_task=1, codec="h264-losless", **common)


@pytest.mark.parametrize(
    ("tasks", "noise", "noise_tasks"),
    [
        (("battery_sorting", "wire_selection", "valve_operation"), 0.05, DART_TASKS),
        (("wire_selection", "valve_operation"), 0.05, ("valve_operation",)),
        (("battery_sorting",), 0.05, None),  # every task it runs
        (("wire_selection",), 0.0, None),  # none of them: clean
    ],
)
def test_the_default_dart_noise_lands_on_the_battery_and_valve_the_pipeline_runs(
    tmp_path, tasks, noise, noise_tasks
):
    config = PipelineConfig(tmp_path, tasks, 1, 32, ("rgb_only",), {"size": "tiny"})
    assert (config.action_noise, config.noise_tasks) == (noise, noise_tasks)


def test_an_unknown_noise_task_is_refused(tmp_path):
    with pytest.raises(InvalidValueError, match="unknown noise task 'valve'"):
        PipelineConfig(tmp_path, ("battery_sorting",), 1, 32, (), noise_tasks=("valve",))


def test_pipelines_share_a_dataset_and_evaluate_on_validation_seeds(tmp_path):
    shared = tmp_path / "shared_data"
    common = dict(tasks=("battery_sorting",), episodes_per_task=1, image_size=32, trials=1)
    common |= dict(presets=("rgb_only",), data_dir=shared, progress=False, max_steps=3)
    train = {"size": "tiny", "steps": 2, "batch_size": 4, "warmup_steps": 0}
    first = Pipeline(PipelineConfig(root=tmp_path / "a", train_overrides=train, **common))
    first.collect()
    # The default codec is lossless: the stored frames are the renders evaluation would see.
    reader = DatasetReader(shared)
    assert reader.features["observation.images.wrist"]["info"]["video.pix_fmt"] == "rgb24"
    second = Pipeline(
        PipelineConfig(
            root=tmp_path / "b",
            train_overrides={**train, "seed": 1},
            eval_seed_start=VALIDATION_SEED_START,
            **common,
        )
    )
    assert second.collect()["result"]["episodes"] == 1  # the shared dataset, not a new one
    assert not (tmp_path / "b" / "data").exists()
    second.train("rgb_only")
    second.evaluate("rgb_only", "battery_sorting")
    results = second.eval_dir("rgb_only", "battery_sorting") / "results.json"
    seeds = [e["seed"] for e in strict_json.loads(results.read_text())["tasks"][
        "battery_sorting"]["episodes"]]  # fmt: skip
    assert seeds == [VALIDATION_SEED_START]
    np.testing.assert_array_equal(
        DatasetReader(shared).column("observation.state", 0), reader.column("observation.state", 0)
    )
    # A pipeline that would train the run otherwise refuses to evaluate it as its own.
    other = Pipeline(
        PipelineConfig(
            root=tmp_path / "c",
            train_overrides={**train, "seed": 2},
            runs_dir=tmp_path / "b" / "runs",
            **common,
        )
    )
    with pytest.raises(InvalidValueError, match=r"another config .*\(seed: 1 there, 2 here\)"):
        other.evaluate("rgb_only", "battery_sorting")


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
    # the labels' oracle rule is recorded with the data, and the study reports it with its own
    assert pipeline.stage_result("collect")["label_rule"] == label_rule_id(["battery_sorting"])
    protocol = study_payload(pipeline, {}, {}, planning=True, complete=False)["protocol"]
    assert protocol["label_rule"]["data"] == protocol["label_rule"]["id"]
    assert protocol["label_rule"]["rule"]["battery_sorting"]["transporting"] == [
        "external", "thermal"
    ]  # fmt: skip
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


def test_a_dagger_round_trains_on_the_demonstrations_and_the_labelled_rollouts(
    tmp_path, monkeypatch
):
    from selvla.study import pipeline

    executions = []

    def recording(policy, **execution):  # the rollouts execute chunks as evaluation does
        executions.append(execution)
        return DaggerExpert(policy, **execution)

    monkeypatch.setattr(pipeline, "DaggerExpert", recording)
    shared = tmp_path / "shared_data"
    common = dict(tasks=("battery_sorting",), episodes_per_task=1, image_size=32, trials=1)
    common |= dict(presets=("rgb_only",), data_dir=shared, progress=False, max_steps=3)
    train = {"size": "tiny", "steps": 2, "batch_size": 4, "warmup_steps": 0}
    base = Pipeline(PipelineConfig(root=tmp_path / "base", train_overrides=train, **common))
    base.collect()
    base.train("rgb_only")
    driver = base.run_dir("rgb_only") / "policy"
    dagger = Pipeline(
        PipelineConfig(
            root=tmp_path / "dagger",
            train_overrides=train,
            dagger_policy=driver,
            dagger_episodes=1,
            **common,
        )
    )
    dagger.claim()
    dagger.collect()
    assert base.dagger() == {} and base.train_data == shared
    result = dagger.dagger()
    assert result["rollouts"] == {"episodes": 1, "frames": 3}  # capped at max_steps
    assert executions[0]["execute_steps"] == 1 and executions[0]["temporal_ensemble"] == 0.01
    assert result["merged"]["episodes"] == 2
    merged = DatasetReader(dagger.train_data)
    assert [e.seed for e in merged.episodes] == [0, DAGGER_FIRST_SEED]
    # The demonstration comes through unchanged; the rollout is labelled, not demonstrated.
    np.testing.assert_array_equal(
        merged.column("action", 0), DatasetReader(shared).column("action", 0)
    )
    assert dagger.train("rgb_only")["result"]["steps"] == 2
    described = json.loads((tmp_path / "dagger" / "pipeline.json").read_text())
    assert described["dagger"] == {"policy": str(driver), "episodes": 1}
    # A second round aggregates: its rollout is merged onto what the first round trained on.
    second = Pipeline(
        PipelineConfig(
            root=tmp_path / "second",
            train_overrides=train,
            dagger_policy=dagger.run_dir("rgb_only") / "policy",
            dagger_episodes=1,
            dagger_onto=dagger.train_data,
            **common,
        )
    )
    second.claim()
    assert second.dagger()["merged"]["episodes"] == 3
    seeds = [e.seed for e in DatasetReader(second.train_data).episodes]
    assert seeds == [0, DAGGER_FIRST_SEED, DAGGER_FIRST_SEED]


def test_a_study_goes_on_from_its_record_on_a_fresh_root_with_the_same_demonstrations(tmp_path):
    record = tmp_path / "record"
    common = dict(tasks=("battery_sorting",), episodes_per_task=1, image_size=32, trials=1)
    common |= dict(presets=("rgb_only",), progress=False, max_steps=3, record=record)
    common |= dict(train_overrides={"size": "tiny", "steps": 2, "batch_size": 4})

    def collected(root):
        pipeline = Pipeline(PipelineConfig(root=root, **common))
        pipeline.claim()
        pipeline.collect()
        pipeline.collect_heldout(episodes_per_task=1)
        return pipeline

    first = collected(tmp_path / "first")
    assert first.restore() == []
    prints = {"data": fingerprint(first.data), "heldout": fingerprint(first.heldout)}
    assert json.loads((record / "data.json").read_text()) == prints
    first.train("rgb_only")
    first.evaluate("rgb_only", "battery_sorting")
    first.offline("rgb_only")
    first.record_preset("rgb_only")

    second = collected(tmp_path / "second")  # the first root is gone, say
    assert second.restore() == ["rgb_only"]  # the collection is deterministic: it matches
    assert not second.run_dir("rgb_only").exists()  # finished: nothing to train again
    tasks = ("battery_sorting",)
    scores = report.trial_scores(second, "rgb_only", tasks)
    assert scores == report.trial_scores(first, "rgb_only", tasks) and scores
    payload = table1.root_payload(second, planning=True)
    assert list(payload["presets"]) == ["rgb_only"]
    assert set(payload["stage_commits"]) >= set(second.preset_stages("rgb_only"))
    second.record_preset("rgb_only")  # the same files: recording it again changes nothing
    marker = tmp_path / "second" / "stages" / "train_rgb_only.json"
    original = marker.read_bytes()
    marker.write_bytes(original + b" ")  # as if this root had trained it itself
    with pytest.raises(InvalidValueError, match=r"was run under .* too"):
        second.restore()
    marker.write_bytes(original)

    changed = Pipeline(PipelineConfig(root=tmp_path / "second", **common))
    changed.train_config = lambda preset: train_config(preset, **common["train_overrides"], seed=5)
    with pytest.raises(InvalidValueError, match=r"another config .*\(seed: 0 there, 5 here\)"):
        changed.restore()  # the preset's definition changed since it was recorded
    results = record / "eval" / "rgb_only" / "battery_sorting" / "results.json"
    results.write_text(results.read_text() + " ")
    with pytest.raises(InvalidValueError, match=r"results.json: missing or altered since"):
        second.restore()

    third = collected(tmp_path / "third")
    video = next(third.data.glob("videos/*/*/*.mp4"))
    video.write_bytes(video.read_bytes() + b"\0")  # another collection than the record's
    with pytest.raises(InvalidValueError, match="differ from those the presets in"):
        third.restore()
    assert not (tmp_path / "third" / "stages" / "train_rgb_only.json").exists()
    other = Pipeline(PipelineConfig(root=tmp_path / "fourth", **{**common, "trials": 2}))
    with pytest.raises(InvalidValueError, match=rf"{record} holds .*\(trials\).*another --record"):
        other.claim()
    assert not (tmp_path / "fourth" / "pipeline.json").exists()  # refused before claiming either
    with pytest.raises(InvalidValueError, match="record with dagger_policy"):
        PipelineConfig(root=tmp_path, **common, dagger_policy=tmp_path / "policy")
