from selvla.cli import main


def test_help_lists_every_verb(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for verb in ("collect", "label", "train", "eval", "bench", "demo"):
        assert verb in out


def test_unknown_verb_names_the_closest(capsys):
    assert main(["colect"]) == 2
    assert "did you mean 'collect'" in capsys.readouterr().err
