"""The study's report (`selvla.study.report`) on a synthetic result: the table, the ceiling and
the long-horizon figure, without running the study."""

import json

import pytest

from selvla.eval.wilson import rate_with_interval
from selvla.study import report, table1
from selvla.study.competence import Recipe
from selvla.study.pipeline import Pipeline, PipelineConfig
from selvla.train.config import TABLE1_POLICIES


def _task(k_first, k_second, n=50):
    subtasks = {"first": rate_with_interval(k_first, n), "second": rate_with_interval(k_second, n)}
    chain = [rate_with_interval(k_first, n), rate_with_interval(min(k_first, k_second), n)]
    average = (k_first + k_second) / (2 * n)
    return {"subtasks": subtasks, "chain": chain, "average": average, "router": None}


def _offline(error):
    phase = {"frames": 12, "error": error, "labels": {"external": 1, "thermal": 0.25, "tactile": 1}}
    return {"tasks": {"a": {"phases": {"grasping": phase}, "error": error, "frames": 12}},
            "error": error, "frames": 12}  # fmt: skip


def test_markdown_and_figure_from_a_synthetic_study(tmp_path):
    payload = {
        "reduced": True,
        "complete": True,
        "note": "REDUCED planning run",
        "protocol": {
            "episodes_per_task": 2,
            "trials_per_task": 10,
            "train": {"steps": 5, "batch_size": 4},
            "image_size": 32,
            "eval_seeds": "100000..100009 per task",
        },
        "presets": {
            "rgb_only": report.preset_summary({"a": _task(0, 0), "b": _task(2, 1)}),
            "router_wrist_prompt": report.preset_summary({"a": _task(9, 8), "b": _task(7, 7)}),
        },
        "offline": {
            "rgb_only": _offline(0.9),
            "router_wrist_prompt": _offline(0.4),
        },
        "paired_vs_static": {"router_wrist_prompt": {"mean": 0.5, "ci95": [0.25, 0.75]}},
        "paired_vs_ceiling": {
            "router_wrist_prompt": {
                "mean": -0.1,
                "ci95": [-0.2, 0.0],
                "tasks": {
                    "a": {"mean": -0.2, "ci95": [-0.4, 0.0]},
                    "b": {"mean": 0.0, "ci95": [0.0, 0.0]},
                },
            },
        },
        "ceiling": {
            "preset": "privileged_router",
            "tasks": {"a": 0.9, "b": 0.8},
            "average": 0.85,
            "threshold": 0.8,
            "valid": True,
        },
        "stage_seconds": {"collect": 3.0, "train_rgb_only": 10.0},
        "training_seconds_all_calls": {"train_rgb_only": 25.0},
        "stage_commits": {"collect": "7f6fe10" + "0" * 33, "train_rgb_only": "ab12cd3e-dirty"},
    }
    router = payload["presets"]["router_wrist_prompt"]["tasks"]
    router["a"]["router"] = {"top1_in_oracle": 0.5}
    payload["offline"]["router_wrist_prompt"]["tasks"]["a"]["router"] = {"top1_in_oracle": 0.75}
    text = report.to_markdown(payload)
    assert "| Router: Wrist + Prompt | 0.50 / 0.75 | — / — |" in text  # task b: no router logged
    assert "REDUCED" in text
    assert "| a | first | 0% (0/50)" in text
    assert "Router: Wrist + Prompt" in text and "w/o Multimodal" in text
    assert "**17.0%**" in text  # task a of the router: (9 + 8) / 100
    assert "| **Δ vs w/ Multimodal, paired** | | — | +50.0 [+25.0, +75.0] |" in text
    # Per task only where the payload has them: against the ceiling, not static fusion.
    ceiling_row = (
        "| Router: Wrist + Prompt | Ceiling: Router + hidden variable | -20.0 [-40.0, +0.0]"
    )
    assert ceiling_row + " | +0.0 [+0.0, +0.0] | -10.0 [-20.0, +0.0] |" in text
    assert "| Router: Wrist + Prompt | w/ Multimodal |" not in text
    assert "| a | grasping (12) | 0.25 | 1.00 | 0.900 | **0.400** |" in text  # best in bold
    assert "| collect | 3 |  | 7f6fe10 |" in text
    assert "| train_rgb_only | 10 | 25 | ab12cd3-dirty |" in text  # resumed: 25 s in all
    assert "Sum of stage times: 0.00 h." in text and "count them: 0.01 h." in text
    payload["offline"]["router_wrist_prompt"]["tasks"]["a"]["phases"]["grasping"][
        "tool_tip_error_mm"
    ] = 12.4  # a probe that measured the tool-tip error shows it beside the normalised one
    assert "| 0.900 | **0.400** / 12 mm |" in report.to_markdown(payload)
    stored = payload["presets"]["rgb_only"]["tasks"]["a"]["chain"][0]
    stored["ci95"][0] = 6.9e-18  # a 0/50 bound as the old Wilson code stored it
    path = report.plot_long_horizon(payload, tmp_path / "long_horizon.png")
    assert path.stat().st_size > 1000


def test_table1_pairs_every_preset_with_a_baseline_by_seed_and_per_task(tmp_path):
    class Folders:
        def eval_dir(self, preset, task):
            return tmp_path / preset / task

    def write(preset, task, successes):
        episodes = [
            {"seed": 100000 + i, "subtask_success": {"a": s, "b": False}}
            for i, s in enumerate(successes)
        ]
        (tmp_path / preset / task).mkdir(parents=True)
        (tmp_path / preset / task / "results.json").write_text(
            json.dumps({"tasks": {task: {"episodes": episodes}}})
        )

    write("static_multimodal", "t", [True, False, False, False])
    write("router_wrist_prompt", "t", [True, True, True, False])
    write("static_multimodal", "u", [True, True, True, True])
    write("router_wrist_prompt", "u", [True, True, True, True])
    presets = ["static_multimodal", "router_wrist_prompt"]
    paired = report.paired_with(Folders(), presets, ("t", "u"), report.BASELINE)
    assert list(paired) == ["router_wrist_prompt"]
    # Task t: 2 of 4 trials gain half their sub-tasks; task u: the same trials, no difference.
    router = paired["router_wrist_prompt"]
    assert router["mean"] == pytest.approx(0.125) and router["trials"] == 8
    assert router["tasks"]["t"]["mean"] == pytest.approx(0.25)
    assert router["tasks"]["u"] == {"mean": 0.0, "ci95": [0.0, 0.0], "trials": 4}
    assert report.paired_with(Folders(), presets[1:], ("t",), report.BASELINE) == {}


def test_the_ceiling_below_the_bar_on_one_task_marks_the_study_not_yet_valid():
    presets = {
        "rgb_only": report.preset_summary({"a": _task(9, 8), "b": _task(7, 7)}),
        "privileged_router": report.preset_summary({"a": _task(50, 45), "b": _task(40, 39)}),
    }
    found = table1.ceiling(presets)
    assert found["tasks"] == {"a": 0.95, "b": 0.79} and not found["valid"]
    assert found["exceeded_by"] == {}
    text = "\n".join(report.ceiling_markdown(found))
    assert "**the study is not yet valid**" in text and "Router + hidden variable" in text
    presets["privileged"] = report.preset_summary({"a": _task(9, 1), "b": _task(9, 1)})
    assert table1.ceiling(presets)["tasks"] == found["tasks"]  # the RGB ceiling decides nothing
    presets["router_wrist_prompt"] = report.preset_summary({"a": _task(9, 8), "b": _task(45, 40)})
    found = table1.ceiling(presets)
    assert found["exceeded_by"] == {"b": ["router_wrist_prompt"]}  # one policy bounds nothing
    assert "exceeded on b by Router: Wrist + Prompt" in "\n".join(report.ceiling_markdown(found))
    presets["privileged_router"] = report.preset_summary({"a": _task(50, 45), "b": _task(40, 40)})
    assert table1.ceiling(presets)["valid"]  # 80 % on every task is enough
    assert table1.ceiling({"rgb_only": presets["rgb_only"]}) == {}  # not evaluated yet


def test_the_full_protocol_trains_with_the_competence_recipe_and_every_study_preset():
    full = table1.train_overrides(table1.FULL["steps"], table1.FULL["batch_size"], "cpu")
    assert full == Recipe().train  # so the recipe's finished runs resume here as they are
    extra = {"privileged", "privileged_router", "router_wrist_prompt_sigmoid"}
    assert extra | set(table1.LABELING_STUDY) <= set(table1.STUDY_PRESETS)
    assert set(TABLE1_POLICIES) <= set(table1.STUDY_PRESETS)


def test_invocations_sharing_a_root_each_report_every_preset_finished_there(tmp_path):
    common = dict(root=tmp_path, tasks=("battery_sorting",), episodes_per_task=1, image_size=32)
    common |= dict(train_overrides={"size": "tiny"})
    mine = Pipeline(PipelineConfig(presets=("rgb_only",), **common))
    other = Pipeline(PipelineConfig(presets=("router_wrist_prompt", "privileged_router"), **common))
    mine.stage("eval_rgb_only_battery_sorting", lambda: _task(9, 8))
    mine.stage("offline_rgb_only", lambda: _offline(0.9))
    other.stage("eval_router_wrist_prompt_battery_sorting", lambda: _task(20, 10))  # no probe yet
    other.stage("eval_privileged_router_battery_sorting", lambda: _task(45, 40))
    other.stage("offline_privileged_router", lambda: _offline(0.5))
    mine.stage("train_rgb_only", lambda: {"steps": 2, "metrics": {}, "total_seconds": 7.0})
    for preset in ("rgb_only", "privileged_router"):  # what the evaluations wrote
        folder = mine.eval_dir(preset, "battery_sorting")
        folder.mkdir(parents=True)
        episode = {"seed": 100000, "subtask_success": {"a": preset == "rgb_only"}}
        tasks = {"battery_sorting": {"episodes": [episode]}}
        (folder / "results.json").write_text(json.dumps({"tasks": tasks}))
    payload = table1.root_payload(mine, planning=True)
    assert list(payload["presets"]) == ["rgb_only", "privileged_router"]  # the study's order
    assert payload["ceiling"]["tasks"] == {"battery_sorting": 0.85} and payload["ceiling"]["valid"]
    assert not payload["complete"]
    assert payload["paired_vs_ceiling"]["rgb_only"]["mean"] == 1.0
    assert payload["training_seconds_all_calls"] == {"train_rgb_only": 7.0}
