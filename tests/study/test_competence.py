"""The competence ablation at toy scale: arms share what they can, are paired with the recipe
on validation seeds, and the test seeds are only touched by `test=True`."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from selvla.core.errors import InvalidValueError
from selvla.data.collect import DART_TASKS
from selvla.eval.rollout import EVAL_SEED_START, VALIDATION_SEED_START
from selvla.sim.tasks import label_rule_id
from selvla.study import competence
from selvla.train.config import train_config

TINY = competence.Recipe(
    preset="rgb_only",
    episodes_per_task=1,
    train={"size": "tiny", "steps": 2, "batch_size": 4, "warmup_steps": 0},
    image_size=32,
    max_steps=4,
)
TASKS = ("battery_sorting",)


def test_arms_share_data_and_runs_only_where_nothing_they_train_differs(tmp_path):
    names = ["receding_8", "recipe", "h264", "random_shift"]
    setups = {s.name: s for s in competence.arm_setups(tmp_path, names, TINY, 2, TASKS)}
    config = {name: s.pipeline.config for name, s in setups.items()}
    # Executing differently reuses the recipe's run, whichever order the arms come in.
    assert config["receding_8"].runs_dir == config["recipe"].runs_dir
    assert not setups["receding_8"].trains and setups["recipe"].trains
    assert (config["receding_8"].execute_steps, config["receding_8"].temporal_ensemble) == (8, None)
    assert (config["recipe"].execute_steps, config["recipe"].temporal_ensemble) == (1, 0.01)
    # Training differently trains its own run; another codec is another dataset.
    assert config["random_shift"].runs_dir != config["recipe"].runs_dir
    assert config["random_shift"].data_dir == config["recipe"].data_dir
    assert config["h264"].data_dir != config["recipe"].data_dir
    assert config["random_shift"].train_overrides["policy_overrides"] == {"random_shift": 4}
    assert {c.eval_seed_start for c in config.values()} == {VALIDATION_SEED_START}


def test_an_arm_sampling_the_recipes_policy_differently_shares_its_run(tmp_path):
    names = ["noise_1", "recipe", "query_every_4"]
    listed = competence.arm_setups(tmp_path, names, TINY, 2, TASKS, collect_workers=2)
    setups = {s.name: s for s in listed}
    config = {name: s.pipeline.config for name, s in setups.items()}
    assert {c.collect_workers for c in config.values()} == {2}
    assert config["noise_1"].runs_dir == config["recipe"].runs_dir
    assert config["query_every_4"].runs_dir == config["recipe"].runs_dir
    assert [n for n, s in setups.items() if s.trains] == ["recipe"]
    assert (config["query_every_4"].execute_steps, config["query_every_4"].temporal_ensemble) == (
        4,
        0.01,
    )
    assert config["noise_1"].noise_temperature == 1.0
    assert config["recipe"].noise_temperature is None  # the policy's own, the recipe's 0.5


def test_the_old_recipe_undoes_every_lever_that_became_the_default(tmp_path):
    (setup,) = competence.arm_setups(tmp_path, ["recipe_v4"], competence.Recipe(), 2, TASKS)
    config = setup.pipeline.config
    train = train_config(config.presets[0], **config.train_overrides)
    policy = train.policy_config()
    assert train.ema_decay == 0.0 and setup.trains
    assert not policy.delta_actions and not policy.previous_action and policy.flow_samples == 4
    assert policy.noise_temperature == 1.0  # exported as v4 sampled, not only evaluated so
    assert (config.temporal_ensemble, config.execute_steps) == (None, 8)


def test_the_test_seeds_only_with_test_and_never_retrained(tmp_path):
    (setup,) = competence.arm_setups(tmp_path, ["random_shift"], TINY, 2, TASKS, test=True)
    assert setup.pipeline.config.eval_seed_start == EVAL_SEED_START
    assert not setup.trains  # the run chosen on validation seeds is the one measured
    assert setup.pipeline.config.runs_dir == tmp_path / "arms" / "random_shift" / "runs"
    assert "test seeds" in competence.seed_range(2, test=True)


def test_an_unknown_arm_names_the_closest(tmp_path):
    with pytest.raises(InvalidValueError, match="random_shift"):
        competence.arm_setups(tmp_path, ["random_shif"], TINY, 2, TASKS)


def test_a_tiny_ablation_pairs_every_arm_with_the_recipe(tmp_path):
    setups = competence.arm_setups(tmp_path, ["recipe", "receding_8"], TINY, 2, TASKS)
    results = competence.run_arms(setups)
    seeds = competence.seed_range(2, test=False)
    payload = competence.competence_payload(setups, results, TINY, seeds, reduced=True)
    assert set(payload["presets"]) == {"recipe", "receding_8"}
    task = payload["presets"]["recipe"]["tasks"]["battery_sorting"]
    assert task["task_success"]["trials"] == 2
    assert list(payload["paired_vs_recipe"]) == ["receding_8"]
    assert payload["paired_vs_recipe"]["receding_8"]["trials"] == 2
    assert payload["arms"]["receding_8"]["trained_its_own_policy"] is False
    assert payload["arms"]["recipe"]["label_rule"] == label_rule_id(TASKS)
    text = competence.competence_markdown(payload)
    assert "REDUCED" in text and "validation seeds 300000..300001" in text
    assert "| receding_8 | receding-horizon execution, 8 of each 16-step chunk," in text
    # Every episode that missed a sub-task (all of them, for an untrained tiny policy) is
    # counted under the phase it ended in.
    assert task["task_success"]["successes"] == 0
    assert sum(task["failed_in"].values()) == task["trials"]
    assert "Where the failed episodes ended" in text
    # ... and its grasps are counted (the env reports its gripper).
    assert task["grasps"]["failed_episodes"] == task["trials"]
    assert "Why they failed: failed episodes with a grasp" in text
    # An arm evaluated before grasps were counted keeps its row, marked unknown.
    del payload["presets"]["receding_8"]["tasks"]["battery_sorting"]["grasps"]
    assert "| receding_8 | ? |" in competence.competence_markdown(payload)
    for arm in payload["presets"].values():
        arm["tasks"]["battery_sorting"].pop("grasps", None)
    assert "Why they failed" not in competence.competence_markdown(payload)


def test_the_recipe_and_the_training_length_arm_draw_success_vs_steps_curves(tmp_path):
    names = ["recipe", "steps_20k", "no_previous_action", "noise_1"]
    setups = {
        s.name: s for s in competence.arm_setups(tmp_path, names, competence.Recipe(), 2, TASKS)
    }
    assert competence.curve_steps(setups["recipe"]) == [2500, 5000, 7500, 10000]
    assert competence.curve_steps(setups["steps_20k"]) == [10000, 20000]
    assert competence.curve_steps(setups["no_previous_action"]) == []
    assert competence.curve_steps(setups["noise_1"]) == []  # the recipe's run, not its own
    odd = competence.Recipe(train={**competence.Recipe().train, "export_every": 2000})
    (recipe,) = competence.arm_setups(tmp_path / "odd", ["recipe"], odd, 2, TASKS)
    with pytest.raises(InvalidValueError, match="export_every is 2000"):
        competence.curve_steps(recipe)


def test_every_arm_makes_a_valid_training_config(tmp_path):
    setups = competence.arm_setups(tmp_path, list(competence.ARMS), competence.Recipe(), 2, TASKS)
    for setup in setups:
        config = setup.pipeline.config
        policy = train_config(config.presets[0], **config.train_overrides).policy_config()
        assert config.execute_steps <= policy.horizon, setup.name
    chunk = next(s for s in setups if s.name == "chunk_32").pipeline.config
    assert chunk.train_overrides["horizon"] == 32


def test_a_dagger_arm_trains_its_own_run_on_the_rollouts_of_the_arm_it_names(tmp_path):
    names = ["dagger_100", "demos_100"]
    setups = {
        s.name: s for s in competence.arm_setups(tmp_path, names, competence.Recipe(), 2, TASKS)
    }
    dagger, base = setups["dagger_100"], setups["demos_100"]
    preset = competence.Recipe().preset
    assert dagger.pipeline.config.dagger_policy == base.pipeline.run_dir(preset) / "policy"
    assert dagger.pipeline.config.data_dir == base.pipeline.config.data_dir
    assert dagger.pipeline.train_data == tmp_path / "arms" / "dagger_100" / "dagger_data"
    assert dagger.trains and dagger.pipeline.run_dir(preset) != base.pipeline.run_dir(preset)
    assert base.pipeline.config.dagger_policy is None


def test_a_finetuning_arm_starts_from_the_run_it_names(tmp_path):
    names = ["dagger_finetune", "finetune_2500", "recipe"]
    setups = {
        s.name: s for s in competence.arm_setups(tmp_path, names, competence.Recipe(), 2, TASKS)
    }
    preset = competence.Recipe().preset
    base_run = str(setups["recipe"].pipeline.run_dir(preset))
    for name in ("dagger_finetune", "finetune_2500"):
        config = setups[name].pipeline.config
        assert config.train_overrides["init_from"] == base_run, name
        assert config.train_overrides["steps"] == competence.FINETUNE["steps"]
        assert setups[name].trains and config.data_dir == setups["recipe"].pipeline.config.data_dir
        assert competence.ARMS[name].builds_on()
    # The control differs from the DAgger arm only in the rollouts.
    assert setups["finetune_2500"].pipeline.config.dagger_policy is None
    assert setups["dagger_finetune"].pipeline.config.dagger_policy == Path(base_run) / "policy"
    assert "init_from" not in setups["recipe"].pipeline.config.train_overrides
    assert not competence.ARMS["recipe"].builds_on()


def test_a_second_dagger_round_aggregates_the_first_rounds_data(tmp_path):
    names = ["dagger_finetune_2", "dagger_finetune", "recipe"]
    setups = {
        s.name: s for s in competence.arm_setups(tmp_path, names, competence.Recipe(), 2, TASKS)
    }
    preset = competence.Recipe().preset
    second, first = setups["dagger_finetune_2"].pipeline, setups["dagger_finetune"].pipeline
    assert second.config.dagger_policy == first.run_dir(preset) / "policy"
    assert second.config.dagger_onto == first.train_data  # demonstrations and the first round
    assert second.config.train_overrides["init_from"] == str(first.run_dir(preset))
    assert first.config.dagger_onto is None  # the first round merges onto the demonstrations
    assert [competence._build_depth(n) for n in names] == [2, 1, 0]


def test_a_dagger_finetuning_round_is_paired_with_its_control(tmp_path, monkeypatch):
    # Two fine-tuning steps and one rollout per task instead of the study's 2,500 and 50.
    short = {**competence.FINETUNE, "steps": 2, "warmup_steps": 0}
    for name, episodes in (("dagger_finetune", 1), ("finetune_2500", 50)):
        arm = replace(competence.ARMS[name], train=short, dagger_episodes=episodes)
        monkeypatch.setitem(competence.ARMS, name, arm)
    # Listed before the recipe they start from: they are trained after it all the same.
    names = ["dagger_finetune", "finetune_2500", "recipe"]
    setups = competence.arm_setups(tmp_path, names, TINY, 2, TASKS, progress=False)
    results = competence.run_arms(setups)
    seeds = competence.seed_range(2, test=False)
    payload = competence.competence_payload(setups, results, TINY, seeds, reduced=True)
    assert set(payload["paired_vs_recipe"]) == {"dagger_finetune", "finetune_2500"}
    delta = payload["paired_vs_control"]["dagger_finetune"]
    assert delta["control"] == "finetune_2500" and delta["trials"] == 2
    assert list(payload["paired_vs_control"]) == ["dagger_finetune"]
    assert payload["arms"]["dagger_finetune"]["init_from"] == "recipe"
    dagger = setups[0].pipeline
    assert dagger.stage_result("dagger_rollouts")["episodes"] == 1
    assert "dagger_finetune minus its control finetune_2500" in competence.competence_markdown(
        payload
    )


def _summary(average):
    rate = {"successes": 1, "trials": 2, "rate": 0.5, "ci95": [0.1, 0.9]}
    task = {"average": average, "subtasks": {}, "task_success": rate}
    return {"tasks": {"battery_sorting": task}, "average": average}


def _ablation(arm, average, seeds, preset="router_wrist_prompt"):
    return {
        "reduced": False,
        "recipe": {"preset": preset},
        "presets": {"recipe": _summary(0.1), arm: _summary(average)},
        "arms": {arm: {"about": "the final recipe"}},
        "seeds": seeds,
        "trials_per_task": 2,
        "_meta": {"commit": "abc1234"},
    }


def test_the_final_payload_picks_each_presets_arm_and_says_where_it_came_from():
    ceiling = _ablation("best", 0.9, "validation seeds 300000..", preset="privileged")
    validation = {
        "privileged": ("competence_p", ceiling, "best"),
        "router_wrist_prompt": ("competence_r", _ablation("best", 0.6, "validation seeds"), "best"),
    }
    test = {
        "router_wrist_prompt": ("competence_t", _ablation("best", 0.5, "the test seeds"), "best")
    }
    payload = competence.final_payload(validation, test)
    assert payload["presets"]["privileged"]["average"] == 0.9
    assert payload["presets"]["router_wrist_prompt"]["tasks"]["battery_sorting"]["average"] == 0.6
    assert payload["test_presets"]["router_wrist_prompt"]["average"] == 0.5
    source = payload["sources"]["validation"]["privileged"]
    assert source == {
        "results": "results/competence_p.json",
        "arm": "best",
        "about": "the final recipe",
        "seeds": "validation seeds 300000..",
        "trials_per_task": 2,
        "commit": "abc1234",
    }
    text = competence.final_markdown(payload)
    assert "| privileged | results/competence_p.json `best`" in text and "On test seeds" in text


def test_the_final_payload_refuses_an_unknown_preset_or_arm():
    payload = _ablation("best", 0.6, "validation seeds")
    with pytest.raises(InvalidValueError, match="router_wrist_prompt"):
        competence.final_payload({"router_wrist_promt": ("competence_r", payload, "best")}, {})
    with pytest.raises(InvalidValueError, match=r"arm of results/competence_r\.json 'bst'"):
        competence.final_payload({"router_wrist_prompt": ("competence_r", payload, "bst")}, {})
    with pytest.raises(InvalidValueError, match="measured 'router_wrist_prompt', not 'privileged'"):
        competence.final_payload({"privileged": ("competence_r", payload, "best")}, {})
    with pytest.raises(InvalidValueError, match="on validation seeds, not on the test seeds"):
        competence.final_payload({}, {"router_wrist_prompt": ("competence_r", payload, "best")})
    reduced = {**payload, "reduced": True}
    with pytest.raises(InvalidValueError, match="REDUCED"):
        competence.final_payload({"router_wrist_prompt": ("competence_r", reduced, "best")}, {})


def test_the_final_payload_pairs_the_presets_by_seed_from_their_evaluations(tmp_path):
    def evaluated(preset, done):
        folder = tmp_path / preset / "battery_sorting"
        folder.mkdir(parents=True)
        episodes = [
            {"seed": seed, "subtask_success": {"a": bool(d), "b": False}}
            for seed, d in enumerate(done)
        ]
        results = {"tasks": {"battery_sorting": {"episodes": episodes}}}
        (folder / "results.json").write_text(json.dumps(results))
        return tmp_path / preset

    ceiling = _ablation("best", 0.9, "validation seeds", preset="privileged")
    validation = {
        "privileged": ("competence_p", ceiling, "best"),
        "router_wrist_prompt": ("competence_r", _ablation("best", 0.6, "validation seeds"), "best"),
    }
    evals = {
        "router_wrist_prompt": evaluated("router_wrist_prompt", [1, 0]),
        "privileged": evaluated("privileged", [1, 1]),
    }
    payload = competence.final_payload(validation, {}, evals)
    (pair,) = payload["paired"]
    assert pair == "privileged minus router_wrist_prompt"  # FINAL_PRESETS order
    assert payload["paired"][pair]["mean"] == pytest.approx(0.25)  # (0 + 0.5) / 2
    assert "- privileged minus router_wrist_prompt" in competence.final_markdown(payload)
    trials = tmp_path / "router_trials.json"  # one `--task all` file reads the same
    trials.write_text((tmp_path / "router_wrist_prompt/battery_sorting/results.json").read_text())
    from_file = competence.final_payload(validation, {}, {**evals, "router_wrist_prompt": trials})
    assert from_file["paired"] == payload["paired"]
    with pytest.raises(InvalidValueError, match="preset with a validation source"):
        competence.final_payload(validation, {}, {"static_multimodal": tmp_path})


def test_the_recovery_arm_collects_its_own_data_with_early_closes(tmp_path):
    names = ["recipe", "recovery_0.5"]
    setups = {s.name: s for s in competence.arm_setups(tmp_path, names, TINY, 2, TASKS)}
    recovery = setups["recovery_0.5"].pipeline.config
    assert recovery.early_close == 0.5 and setups["recipe"].pipeline.config.early_close == 0
    assert recovery.action_noise == 0  # one perturbation per collection
    assert recovery.data_dir.name == "1_h264-lossless_early0.5"
    assert recovery.data_dir != setups["recipe"].pipeline.config.data_dir
    assert setups["recovery_0.5"].trains


def test_the_settle_arms_collect_their_own_settled_data():
    names = ["recipe", "settle_5", "demos_200_settle_5"]
    setups = {
        s.name: s.pipeline.config for s in competence.arm_setups(Path("r"), names, TINY, 2, TASKS)
    }
    assert setups["settle_5"].grasp_settle == 5 and setups["recipe"].grasp_settle == 0
    assert setups["settle_5"].data_dir.name == "1_h264-lossless_dart0.05_settle5"
    assert setups["demos_200_settle_5"].data_dir.name == "200_h264-lossless_dart0.05_settle5"


def test_the_recipe_collects_dart_noise_on_the_battery_and_valve_only():
    names = ["recipe", "dart_0.05", "no_dart"]
    tasks = ("battery_sorting", "wire_selection", "valve_operation")
    setups = {
        s.name: s.pipeline.config
        for s in competence.arm_setups(Path("r"), names, competence.Recipe(), 2, tasks)
    }
    recipe = setups["recipe"]
    assert (recipe.action_noise, recipe.noise_tasks) == (0.05, DART_TASKS)
    assert recipe.data_dir.name == "50_h264-lossless_dart0.05_battery_sorting+valve_operation"
    assert (setups["dart_0.05"].action_noise, setups["dart_0.05"].noise_tasks) == (0.05, None)
    assert setups["dart_0.05"].data_dir.name == "50_h264-lossless_dart0.05"
    assert (setups["no_dart"].action_noise, setups["no_dart"].noise_tasks) == (0.0, None)
    assert setups["no_dart"].data_dir.name == "50_h264-lossless"
    assert len({config.runs_dir for config in setups.values()}) == 3


@pytest.mark.parametrize(
    ("tasks", "folder", "noise_tasks"),
    [
        (("battery_sorting",), "1_h264-lossless_dart0.05", None),  # noise on every task run
        (("wire_selection",), "1_h264-lossless", None),  # on none: clean data
        (
            ("battery_sorting", "wire_selection"),
            "1_h264-lossless_dart0.05_battery_sorting",
            ("battery_sorting",),
        ),
    ],
)
def test_the_recipe_on_fewer_tasks_collects_what_those_tasks_get(tasks, folder, noise_tasks):
    (setup,) = competence.arm_setups(Path("r"), ["recipe"], TINY, 2, tasks)
    assert setup.pipeline.config.data_dir.name == folder
    assert setup.pipeline.config.noise_tasks == noise_tasks


def test_an_arm_read_from_its_earlier_evaluation_is_paired_without_rerunning(tmp_path):
    (first,) = competence.arm_setups(tmp_path / "a", ["recipe"], TINY, 2, TASKS)
    competence.run_arms([first])
    earlier = first.pipeline.eval_dir("rgb_only", TASKS[0]) / "results.json"
    before = json.loads(earlier.read_text())["tasks"][TASKS[0]]

    setups = competence.arm_setups(tmp_path / "b", ["recipe", "random_shift"], TINY, 2, TASKS)
    setups = competence.with_earlier_results(setups, {"recipe": earlier})
    results = competence.run_arms(setups)
    assert not (tmp_path / "b" / "arms" / "recipe").exists()  # neither trained nor evaluated
    assert results["recipe"][TASKS[0]]["average"] == before["average"]
    payload = competence.competence_payload(
        setups, results, TINY, competence.seed_range(2, test=False), reduced=True
    )
    assert payload["paired_vs_recipe"]["random_shift"]["trials"] == 2
    assert payload["arms"]["recipe"]["earlier_results"] == str(earlier)


def test_earlier_results_must_be_that_arms_run_evaluated_alike(tmp_path):
    (first,) = competence.arm_setups(tmp_path / "a", ["recipe"], TINY, 2, TASKS)
    competence.run_arms([first])
    earlier = first.pipeline.eval_dir("rgb_only", TASKS[0]) / "results.json"

    def setups(names, trials=2):
        return competence.arm_setups(tmp_path / "b", names, TINY, trials, TASKS)

    with pytest.raises(InvalidValueError, match="not arm 'random_shift'"):
        competence.with_earlier_results(setups(["random_shift"]), {"random_shift": earlier})
    with pytest.raises(InvalidValueError, match="trials: 2 there, 3 here"):
        competence.with_earlier_results(setups(["recipe"], trials=3), {"recipe": earlier})
    with pytest.raises(InvalidValueError, match="arm 'receding_8' needs the run"):
        competence.with_earlier_results(setups(["recipe", "receding_8"]), {"recipe": earlier})
    with pytest.raises(InvalidValueError, match="not among the arms"):
        competence.with_earlier_results(setups(["random_shift"]), {"recipe": earlier})
    with pytest.raises(InvalidValueError, match="not a `selvla eval` results file"):
        competence.with_earlier_results(setups(["recipe"]), {"recipe": tmp_path / "missing"})
    longer = replace(TINY, train={**TINY.train, "steps": 3})
    (other,) = competence.arm_setups(tmp_path / "c", ["recipe"], longer, 2, TASKS)
    with pytest.raises(InvalidValueError, match="trained with other steps"):
        competence.with_earlier_results([other], {"recipe": earlier})


def test_an_arm_is_paired_with_its_own_earlier_evaluation(tmp_path):
    (first,) = competence.arm_setups(tmp_path / "a", ["recipe"], TINY, 2, TASKS)
    competence.run_arms([first])
    earlier = first.pipeline.eval_dir("rgb_only", TASKS[0]) / "results.json"

    setups = competence.arm_setups(tmp_path / "b", ["recipe"], TINY, 2, TASKS)
    with pytest.raises(InvalidValueError, match="not among the arms"):
        competence.check_before(setups, {"random_shift": earlier})
    with pytest.raises(InvalidValueError, match="trials: 2 there, 3 here"):
        competence.check_before(
            competence.arm_setups(tmp_path / "b", ["recipe"], TINY, 3, TASKS), {"recipe": earlier}
        )
    competence.check_before(setups, {"recipe": earlier})
    results = competence.run_arms(setups)  # trained and evaluated here, unlike --earlier
    assert (tmp_path / "b" / "arms" / "recipe").exists()
    payload = competence.competence_payload(
        setups, results, TINY, competence.seed_range(2, test=False), reduced=True,
        before={"recipe": earlier},
    )  # fmt: skip
    delta = payload["paired_vs_before"]["recipe"]
    then = json.loads(earlier.read_text())["tasks"][TASKS[0]]["average"]
    assert delta["file"] == str(earlier) and delta["trials"] == 2
    assert delta["average"] == pytest.approx(then)
    assert delta["mean"] == pytest.approx(results["recipe"][TASKS[0]]["average"] - then)
    assert delta["by_task"][TASKS[0]]["mean"] == pytest.approx(delta["mean"])  # its one task
    assert "- recipe minus its earlier evaluation" in competence.competence_markdown(payload)


def test_an_arms_trials_file_stands_in_for_it_once_its_run_is_gone(tmp_path):
    from selvla.study.earlier import trials_file
    from selvla.study.report import eval_scores, trial_scores

    (first,) = competence.arm_setups(tmp_path / "a", ["recipe"], TINY, 2, TASKS)
    competence.run_arms([first])
    scores = trial_scores(first.pipeline, "rgb_only", TASKS)
    saved = trials_file(first.pipeline, tmp_path / "trials" / "recipe.json")
    shutil.rmtree(tmp_path / "a")

    setups = competence.arm_setups(tmp_path / "b", ["recipe", "random_shift"], TINY, 2, TASKS)
    (recipe, _) = competence.with_earlier_results(setups, {"recipe": saved})  # accepted
    assert recipe.earlier == saved
    assert eval_scores(dict.fromkeys(TASKS, saved)) == scores and len(scores) == 2


def test_the_blocking_close_arms_evaluate_the_runs_they_hold(tmp_path):
    names = ["recipe", "tactile_shift_24", "close_hold_10", "tactile_shift_24_close_hold_10"]
    setups = {
        s.name: s.pipeline.config
        for s in competence.arm_setups(tmp_path, names, competence.Recipe(), 2, TASKS)
    }
    assert setups["close_hold_10"].runs_dir == setups["recipe"].runs_dir
    assert setups["tactile_shift_24_close_hold_10"].runs_dir == setups["tactile_shift_24"].runs_dir
    assert [setups[n].close_hold for n in names] == [0, 0, 10, 10]
    assert competence.ARMS["tactile_shift_24_close_hold_10"].control == "tactile_shift_24"
