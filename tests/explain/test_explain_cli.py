"""`selvla explain` end to end on a tiny run: a closed-loop episode explained frame by frame,
the figure, the video and the JSON written, and the explained frames self-consistent."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from selvla.cli import main
from selvla.core.errors import InvalidValueError
from selvla.eval.explain import ExplainConfig, explain_episode, faithfulness, load_routed_run
from selvla.model import Policy
from selvla.sim.segmentation import NO_GEOM


def test_explain_episode_frames_are_consistent(tiny_routed_run):
    policy, _ = load_routed_run(tiny_routed_run, [300_000])
    torch.manual_seed(1)
    control = Policy(policy.config, policy.normalizer).eval()
    config = ExplainConfig(max_steps=12, every=3, stride=8)
    episode, groups = explain_episode(
        policy, "valve_operation", 300_000, config, control=control, progress=False
    )
    assert episode.length == 12 and episode.steps == [0, 3, 6, 9]
    assert episode.read_view == "wrist"
    for f in range(len(episode.steps)):
        assert episode.images[f].shape == (32, 32, 3)
        assert episode.maps[f].shape == (3, 32, 32) and episode.maps[f].min() >= 0
        assert episode.ids[f].shape == (32, 32)
        assert episode.weights[f].sum() == pytest.approx(1.0, abs=1e-5)  # softmax router
    ids = np.stack(episode.ids)
    assert (ids != NO_GEOM).any() and ids.min() >= NO_GEOM
    assert set(groups) == {"valve", "handle", "button", "gripper"}
    assert any(np.isin(ids, groups["gripper"]).any(axis=(1, 2)))  # the fingers are in view
    summary = episode.overlap(groups).summary()
    assert "approaching" in summary and "relevant" in summary["approaching"]
    check = faithfulness([episode])
    assert check["frames"] <= 4
    # the control router is explained on the very same frames, and differs from the policy's
    assert len(episode.control_maps) == len(episode.maps)
    assert not np.allclose(episode.control_maps[0], episode.maps[0])
    assert set(episode.overlap(groups, control=True).summary()) == set(summary)


def test_selvla_explain_writes_figure_video_and_json(tiny_routed_run, tmp_path, capsys):
    out = tmp_path / "explain"
    argv = ["explain", "--run", str(tiny_routed_run), "--task", "valve_operation", "--seed",
            "300001", "--max-steps", "10", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads((out / "explain_valve_operation_300001.json").read_text())
    assert (out / "explain_valve_operation_300001.png").stat().st_size > 0
    assert (out / "explain_valve_operation_300001.mp4").stat().st_size > 0
    assert len(summary["key_frames"]) == 9
    assert summary["config"]["method"] == "occlusion"
    assert "faithfulness" in capsys.readouterr().out


def test_training_seeds_and_unrouted_runs_are_refused(tiny_routed_run):
    with pytest.raises(InvalidValueError, match="training seeds"):
        load_routed_run(tiny_routed_run, [0])
    with pytest.raises(InvalidValueError, match="saliency method"):
        ExplainConfig(method="gradcam")


def test_a_policy_exported_mid_training_can_be_explained(tiny_routed_run):
    policy, record = load_routed_run(tiny_routed_run, [300_000], step=1)
    assert policy.router is not None and record["train"]["steps"] == 2
    with pytest.raises(InvalidValueError, match="step_000001"):
        load_routed_run(tiny_routed_run, [300_000], step=5)


def test_a_policy_reading_the_previous_action_is_handed_it(tiny_routed_run):
    policy, _ = load_routed_run(tiny_routed_run, [300_000])
    config = dataclasses.replace(policy.config, previous_action=True)
    history = Policy(config, policy.normalizer).eval()
    episode, _ = explain_episode(
        history, "valve_operation", 300_000, ExplainConfig(max_steps=6, every=3, stride=8),
        progress=False,
    )  # fmt: skip
    assert episode.length == 6 and episode.steps == [0, 3]
    # the phases are read from the world (the approach comes first)
    assert episode.phases[0] == "approaching"


def test_bench_explain_without_a_run_keeps_the_results_file(tmp_path, monkeypatch):
    from selvla.core import bench

    (tmp_path / "benchmarks").symlink_to(bench.project_root() / "benchmarks")
    (tmp_path / "results").mkdir()
    earlier = tmp_path / "results" / "router_attention.json"
    earlier.write_text('{"runs": {"measured": {}}}')
    monkeypatch.setattr(bench, "project_root", lambda: tmp_path)
    with pytest.raises(SystemExit, match="no run to explain"):
        main(["bench", "explain", "--runs", f"gone={tmp_path / 'gone'}"])
    assert earlier.read_text() == '{"runs": {"measured": {}}}'
