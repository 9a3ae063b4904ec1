import json

import pytest

from selvla.cli import main


def test_help_lists_every_verb(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for verb in ("collect", "label", "train", "eval", "bench", "demo"):
        assert verb in out


def test_unknown_verb_names_the_closest(capsys):
    assert main(["colect"]) == 2
    assert "did you mean 'collect'" in capsys.readouterr().err


def test_bench_passes_help_to_the_benchmark(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "sim", "--help"])
    assert "selvla bench sim" in capsys.readouterr().out


def test_bench_competence_refuses_a_results_name_that_is_not_a_file_stem(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "competence", "--results", "../table1", "--arms", "recipe"])
    assert "--results '../table1': expected a file stem" in capsys.readouterr().err


def test_bench_policy_decisions_refuses_a_results_name_that_is_not_a_file_stem(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "policy_decisions", "--results", "a/b"])
    assert "--results 'a/b': expected a file stem" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("privileged", "--final 'privileged': expected PRESET=STEM:ARM"),
        ("privileged=../x:recipe", "STEM must name a file under results/"),
        ("privileged=no_such_results:recipe", "no_such_results.json does not exist"),
    ],
)
def test_bench_competence_final_names_a_bad_source(capsys, item, message):
    assert main(["bench", "competence", "--final", item]) == 2
    assert message in capsys.readouterr().err


def test_bench_competence_final_joins_measured_results_into_competence_json(tmp_path, monkeypatch):
    from selvla.core import bench

    (tmp_path / "benchmarks").symlink_to(bench.project_root() / "benchmarks")
    (tmp_path / "results").mkdir()
    rate = {"successes": 3, "trials": 4, "rate": 0.75, "ci95": [0.3, 0.95]}
    task = {"average": 0.8, "subtasks": {"a": 0.8}, "task_success": rate}
    summary = {"tasks": {"battery_sorting": task}, "average": 0.8}
    source = {
        "reduced": False,
        "recipe": {"preset": "privileged"},
        "presets": {"best": summary},
        "arms": {"best": {"about": "the final recipe"}},
        "seeds": "validation seeds 300000..300003 per task",
        "trials_per_task": 4,
    }
    (tmp_path / "results" / "competence_p.json").write_text(json.dumps(source))
    monkeypatch.setattr(bench, "project_root", lambda: tmp_path)
    item = "privileged=competence_p:best"
    assert main(["bench", "competence", "--final", item, item]) == 2  # given twice
    assert main(["bench", "competence", "--final", item]) == 0
    written = json.loads((tmp_path / "results" / "competence.json").read_text())
    assert written["presets"]["privileged"] == summary and "_meta" in written
    assert written["sources"]["validation"]["privileged"]["results"] == "results/competence_p.json"
    assert "| privileged |" in (tmp_path / "results" / "competence.md").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--data", "demos"], "--data 'demos': expected NAME=DIR"),
        (["--rollouts", "-1"], "--rollouts -1: expected >= 0"),
        (["--results", "a/b"], "--results 'a/b': expected a file stem"),
        (["--fit", "recipe"], "--fit 'recipe': expected NAME=DIR"),
        (["--fit-stride", "0"], "--fit-stride 0: expected >= 1"),
    ],
)
def test_bench_dagger_labels_names_a_bad_argument(capsys, args, message):
    with pytest.raises(SystemExit):
        main(["bench", "dagger_labels", *args])
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "recipe"], "--policy 'recipe': expected NAME=DIR"),
        (["--temperatures", "1", "1.5"], "--temperatures [1.0, 1.5]: each must lie in [0, 1]"),
        (["--stride", "0"], "--stride 0: expected >= 1"),
        (["--results", "a/b"], "--results 'a/b': expected a file stem"),
    ],
)
def test_bench_sampling_names_a_bad_argument(capsys, args, message):
    with pytest.raises(SystemExit):
        main(["bench", "sampling", *args])
    assert message in capsys.readouterr().err
