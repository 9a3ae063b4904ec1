"""`selvla bench faults --resume`: the cells a results file holds are kept, not measured again."""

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
            "--trials", "1", "--image-size", "32", "--name", "f"]  # fmt: skip
    assert main([*args, "--cells", "clean"]) == 0
    first = json.loads((results_root / "f.json").read_text())["runs"]["tiny"]["tasks"]
    assert main([*args, "--resume", "--cells", "clean", "deciding:dropped +watchdog"]) == 0
    written = json.loads((results_root / "f.json").read_text())
    cells = written["runs"]["tiny"]["tasks"]["valve_operation"]
    assert [c["name"] for c in cells] == ["clean", "deciding thermal:dropped +watchdog"]
    # A cell measured again would have taken its own time: the kept one is the first run's.
    assert cells[0] == first["valve_operation"][0] and written["complete"]
    with pytest.raises(SystemExit, match="another setting"):
        main([*args, "--resume", "--trials", "2"])
