"""`selvla bench faults --resume`: the cells results files hold are kept, not measured again."""

import json

import pytest

from selvla.cli import main


@pytest.fixture()
def results_root(tmp_path, monkeypatch):
    """A project root whose results/ is a fresh folder, with the real benchmarks/."""
    from selvla.core import bench

    (tmp_path / "benchmarks").symlink_to(bench.project_root() / "benchmarks")
    (tmp_path / "results").mkdir()
    monkeypatch.setattr(bench, "project_root", lambda: tmp_path)
    return tmp_path / "results"


def test_resume_keeps_measured_cells_and_refuses_other_settings(results_root, tiny_routed_run):
    args = ["bench", "faults", "--run", f"tiny={tiny_routed_run}", "--tasks", "valve_operation",
            "--trials", "1", "--image-size", "32"]  # fmt: skip
    assert main([*args, "--cells", "clean", "--name", "f"]) == 0
    assert main([*args, "--cells", "deciding:dropped +watchdog", "--name", "g"]) == 0
    first, second = (json.loads((results_root / f"{n}.json").read_text()) for n in "fg")
    both = ["--cells", "clean", "deciding:dropped +watchdog", "--name", "f"]
    assert main([*args, *both, "--resume", "f", "g"]) == 0
    written = json.loads((results_root / "f.json").read_text())
    cells = written["runs"]["tiny"]["tasks"]["valve_operation"]
    assert [c["name"] for c in cells] == ["clean", "deciding thermal:dropped +watchdog"]
    # A cell measured again would have taken its own time: the kept ones are the first runs'.
    kept = [run["runs"]["tiny"]["tasks"]["valve_operation"][0] for run in (first, second)]
    assert cells == kept and written["complete"]
    with pytest.raises(SystemExit, match="another setting"):
        main([*args, "--name", "f", "--resume", "--trials", "2"])
    with pytest.raises(SystemExit, match="--resume h: no results file"):
        main([*args, "--name", "f", "--resume", "h"])


def test_the_watchdog_cells_take_the_per_view_counts(results_root, tiny_routed_run):
    args = ["bench", "faults", "--run", f"tiny={tiny_routed_run}", "--tasks", "valve_operation",
            "--trials", "1", "--image-size", "32", "--kinds", "slow"]  # fmt: skip
    assert main([*args, "--cells", "deciding:slow +watchdog", "--name", "default"]) == 0
    counted = ["--frozen-after", "thermal=2", "--name", "counted"]
    assert main([*args, "--cells", "deciding:slow", "deciding:slow +watchdog", *counted]) == 0
    default, written = (json.loads((results_root / f"{n}.json").read_text())
                        for n in ("default", "counted"))  # fmt: skip
    # A 9 Hz sensor queried at 15 Hz repeats 6 frames in 15, each once.
    share = default["runs"]["tiny"]["tasks"]["valve_operation"][0]["watchdog_masked_share"]
    assert 0.3 < share < 0.45
    plain, watched = written["runs"]["tiny"]["tasks"]["valve_operation"]
    assert plain["watchdog_masked_share"] is None and watched["watchdog_masked_share"] == 0
    assert "counts of repeated frames thermal=2" in written["what"]
    with pytest.raises(SystemExit, match="another setting"):
        main([*args, "--name", "default", "--resume", "--frozen-after", "thermal=2"])
