"""The competence ablation at toy scale: arms share what they can, are paired with the recipe
on validation seeds, and the test seeds are only touched by `test=True`."""

from dataclasses import replace
from pathlib import Path

import pytest

from selvla.core.errors import InvalidValueError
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
    names = ["execute_4", "recipe", "h264", "random_shift"]
    setups = {s.name: s for s in competence.arm_setups(tmp_path, names, TINY, 2, TASKS)}
    config = {name: s.pipeline.config for name, s in setups.items()}
    # Executing differently reuses the recipe's run, whichever order the arms come in.
    assert config["execute_4"].runs_dir == config["recipe"].runs_dir
    assert not setups["execute_4"].trains and setups["recipe"].trains
    assert config["execute_4"].execute_steps == 4
    # Training differently trains its own run; another codec is another dataset.
    assert config["random_shift"].runs_dir != config["recipe"].runs_dir
    assert config["random_shift"].data_dir == config["recipe"].data_dir
    assert config["h264"].data_dir != config["recipe"].data_dir
    assert config["random_shift"].train_overrides["policy_overrides"] == {"random_shift": 4}
    assert {c.eval_seed_start for c in config.values()} == {VALIDATION_SEED_START}


def test_an_arm_sampling_another_arms_policy_differently_shares_its_run(tmp_path):
    names = ["combined_noise_1", "combined", "combined_ensemble"]
    setups = {s.name: s for s in competence.arm_setups(tmp_path, names, TINY, 2, TASKS)}
    config = {name: s.pipeline.config for name, s in setups.items()}
    assert config["combined_noise_1"].runs_dir == config["combined"].runs_dir
    assert config["combined_ensemble"].runs_dir == config["combined"].runs_dir
    assert [n for n, s in setups.items() if s.trains] == ["combined"]
    assert config["combined_ensemble"].temporal_ensemble == 0.01
    assert config["combined"].noise_temperature == 0.5
    assert config["combined_noise_1"].noise_temperature is None  # the policy's own, 1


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
    setups = competence.arm_setups(tmp_path, ["recipe", "execute_4"], TINY, 2, TASKS)
    results = competence.run_arms(setups)
    seeds = competence.seed_range(2, test=False)
    payload = competence.competence_payload(setups, results, TINY, seeds, reduced=True)
    assert set(payload["presets"]) == {"recipe", "execute_4"}
    task = payload["presets"]["recipe"]["tasks"]["battery_sorting"]
    assert task["task_success"]["trials"] == 2
    assert list(payload["paired_vs_recipe"]) == ["execute_4"]
    assert payload["paired_vs_recipe"]["execute_4"]["trials"] == 2
    assert payload["arms"]["execute_4"]["trained_its_own_policy"] is False
    assert payload["arms"]["recipe"]["label_rule"] == label_rule_id(TASKS)
    text = competence.competence_markdown(payload)
    assert "REDUCED" in text and "validation seeds 300000..300001" in text
    assert "| execute_4 | 4 executed steps per chunk instead of 8 |" in text
    # Every episode that missed a sub-task (all of them, for an untrained tiny policy) is
    # counted under the phase it ended in.
    assert task["task_success"]["successes"] == 0
    assert sum(task["failed_in"].values()) == task["trials"]
    assert "Where the failed episodes ended" in text


def test_the_recipe_and_the_training_length_arm_draw_success_vs_steps_curves(tmp_path):
    names = ["recipe", "steps_20k", "previous_action", "execute_4"]
    setups = {
        s.name: s for s in competence.arm_setups(tmp_path, names, competence.Recipe(), 2, TASKS)
    }
    assert competence.curve_steps(setups["recipe"]) == [2500, 5000, 7500, 10000]
    assert competence.curve_steps(setups["steps_20k"]) == [10000, 20000]
    assert competence.curve_steps(setups["previous_action"]) == []
    assert competence.curve_steps(setups["execute_4"]) == []  # the recipe's run, not its own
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
    assert chunk.execute_steps == 16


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
