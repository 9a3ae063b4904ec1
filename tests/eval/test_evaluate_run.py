"""`evaluate_run` on the real simulator with a tiny trained run: one short episode."""

import json
import re

import pytest

from selvla.core.errors import CheckpointError, InvalidValueError, UnknownNameError
from selvla.eval.evaluator import evaluate_run


def test_one_short_episode_writes_its_files(tiny_run, tmp_path):
    results = evaluate_run(
        tiny_run,
        ("battery_sorting",),
        out_dir=tmp_path,
        progress=False,
        trials=1,
        max_steps=6,
        execute_steps=4,
        record_trials=1,
        timeline_trials=1,
    )
    task = results["tasks"]["battery_sorting"]
    assert task["episodes"][0]["steps"] == 6
    assert set(task["subtasks"]) == {"normal_battery_on_conveyor", "hot_battery_in_bin"}
    assert task["router"]["steps"] == 6
    names = {p.name for p in tmp_path.iterdir()}
    assert {"results.json", "results.md", "timeline_battery_sorting.png"} <= names
    assert "video_battery_sorting_100000.mp4" in names
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["meta"]["train"]["policy"] == "router_wrist_prompt"


def test_a_noise_temperature_is_evaluated_and_recorded(tiny_run, tmp_path):
    results = evaluate_run(
        tiny_run,
        ("battery_sorting",),
        out_dir=tmp_path,
        progress=False,
        trials=1,
        max_steps=2,
        record_trials=0,
        timeline_trials=0,
        noise_temperature=0.0,
    )
    assert results["meta"]["policy_config"]["noise_temperature"] == 0.0
    with pytest.raises(InvalidValueError, match=re.escape("noise_temperature=2.0")):
        evaluate_run(tiny_run, ("battery_sorting",), out_dir=tmp_path, noise_temperature=2.0)


def test_eval_seeds_that_were_training_seeds_are_refused(tiny_run, tmp_path):
    with pytest.raises(InvalidValueError, match="training seeds"):
        evaluate_run(tiny_run, ("battery_sorting",), out_dir=tmp_path, trials=1, seed_start=0)


def test_unknown_task_gets_the_closest_name(tiny_run, tmp_path):
    with pytest.raises(UnknownNameError, match="did you mean 'battery_sorting'"):
        evaluate_run(tiny_run, ("battery_sortin",), out_dir=tmp_path, trials=1)


def test_run_of_another_format_version_is_refused(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "old"
    shutil.copytree(tiny_run, run)
    record = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**record, "format_version": 0}))
    with pytest.raises(CheckpointError, match="format version 0"):
        evaluate_run(run, ("battery_sorting",), out_dir=tmp_path / "e", trials=1)


def test_policy_checkpoint_of_another_format_version_is_refused(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "old"
    shutil.copytree(tiny_run, run)
    meta_path = run / "policy" / "config.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "format_version": 99}))
    with pytest.raises(CheckpointError, match="format version 99"):
        evaluate_run(run, ("battery_sorting",), out_dir=tmp_path / "e", trials=1)


def test_missing_run_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match=r"config\.json is missing"):
        evaluate_run(tmp_path / "nothing", ("battery_sorting",), trials=1)


def test_a_policy_folder_of_neither_kind_is_refused_by_name(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "odd"
    shutil.copytree(tiny_run, run)
    meta_path = run / "policy" / "config.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({"format_version": 1, "normalizer": meta["normalizer"]}))
    folder = re.escape(str(run / "policy"))
    with pytest.raises(CheckpointError, match=f"{folder} holds neither SelVLA's policy nor"):
        evaluate_run(run, ("battery_sorting",), out_dir=tmp_path / "e", trials=1)
    meta_path.unlink()
    with pytest.raises(CheckpointError, match=f"{folder} is not an exported policy folder"):
        evaluate_run(run, ("battery_sorting",), out_dir=tmp_path / "e", trials=1)
