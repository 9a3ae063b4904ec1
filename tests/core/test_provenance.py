"""Benchmark provenance: the commit a result came from, and whether other code had changed."""

import subprocess

from selvla.core import bench


def _git(repo, *args):
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True)


def test_results_rewritten_by_a_benchmark_do_not_make_the_commit_dirty(tmp_path, monkeypatch):
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "x.json").write_text("{}")
    (tmp_path / "code.py").write_text("")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "init")
    monkeypatch.setattr(bench, "project_root", lambda: tmp_path)
    clean = bench.provenance()["commit"]
    assert clean and not clean.endswith("-dirty") and clean != "unknown"
    (tmp_path / "results" / "x.json").write_text('{"new": 1}')
    assert bench.provenance()["commit"] == clean
    (tmp_path / "code.py").write_text("changed = True\n")
    assert bench.provenance()["commit"] == clean + "-dirty"
