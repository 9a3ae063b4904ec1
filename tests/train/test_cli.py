from selvla.cli import main


def test_preset_typo_is_answered_with_the_closest_name(capsys, tmp_path):
    argv = ["train", "--preset", "router_wrist_promt", "--data", "x", "--out", str(tmp_path / "r")]
    assert main(argv) == 2
    assert "did you mean 'router_wrist_prompt'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_missing_dataset_is_one_clear_line(capsys, tmp_path):
    argv = ["train", "--preset", "rgb_only", "--data", str(tmp_path / "none"), "--out", "r"]
    assert main(argv) == 2
    assert "does not exist" in capsys.readouterr().err


SMALL = ["--size", "tiny", "--batch-size", "4", "--warmup-steps", "0"]


def _run_args(tiny_dataset, tmp_path):
    return ["--data", str(tiny_dataset), "--out", str(tmp_path / "run"), "--no-progress"]


def test_cli_trains_and_resumes(tiny_dataset, tmp_path, capsys):
    common, small = _run_args(tiny_dataset, tmp_path), SMALL
    assert main(["train", "--preset", "rgb_only", *small, "--steps", "1", *common]) == 0
    # --resume without --preset continues the saved config; --steps extends the run
    assert main(["train", "--resume", "--steps", "2", *common]) == 0
    assert "trained 2 steps" in capsys.readouterr().out
    # --preset with --resume keeps the run's length too, instead of the preset's default
    assert main(["train", "--preset", "rgb_only", *small, "--resume", *common]) == 0
    assert "trained 2 steps" in capsys.readouterr().out


def test_resume_refuses_a_shorter_run_or_another_config(tiny_dataset, tmp_path, capsys):
    common, small = _run_args(tiny_dataset, tmp_path), SMALL
    assert main(["train", "--preset", "rgb_only", *small, "--steps", "2", *common]) == 0
    capsys.readouterr()
    assert main(["train", "--resume", "--steps", "1", *common]) == 2
    assert "already at step 2, past steps=1" in capsys.readouterr().err
    assert main(["train", "--resume", "--lr", "0.1", *common]) == 2
    assert "differs from the saved run in ['lr']" in capsys.readouterr().err
