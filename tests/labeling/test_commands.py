"""`selvla label` on a real (tiny) dataset on disk: run, compare, perturb, prompt, CLI errors."""

import json
from pathlib import Path

import numpy as np
import pytest
from chat_server import ChatServer

from selvla.cli import main as selvla
from selvla.core.constants import PHASES
from selvla.core.episode import Episode
from selvla.core.errors import DatasetError
from selvla.labeling import commands
from selvla.labeling.chunking import ChunkConfig
from selvla.labeling.openai_backend import OpenAIBackend, OpenAIConfig
from selvla.labeling.pipeline import LabelConfig, LabelingError
from selvla.labeling.workflow import Workflow, builtin_workflow, load_workflow
from synthetic import make_episode, write_dataset

WORKFLOW = builtin_workflow("battery_sorting")
PROMPT = "Put the normal battery on the conveyor and discard the overheated battery."


def episode(
    seed: int, length: int = 168, workflow: Workflow = WORKFLOW, frames_per_step: int = 12
) -> Episode:
    """An episode of `workflow`'s task whose phases and oracle labels follow its steps."""
    steps = np.minimum(np.arange(length) // frames_per_step, len(workflow.steps) - 1)
    return make_episode(
        length,
        seed,
        workflow.task,
        pixels="noise",
        phase=np.array([PHASES.index(workflow.phase_names[s]) for s in steps], np.int64),
        camera_labels=workflow.camera_labels(steps),
        prompt=PROMPT,
    )


@pytest.fixture
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("labeling") / "ds"
    return write_dataset(root, [episode(seed) for seed in range(2)])


def sources(root):
    return commands.open_reader(root).label_sources


def test_oracle_run_writes_labels_report_and_config(dataset):
    reader = commands.open_reader(dataset)
    backend = commands.make_oracle(reader, commands.resolve_workflows(reader, None))
    report = commands.label_dataset(dataset, backend, LabelConfig(), progress=False)
    assert report["written"] and report["failed"] == 0 and report["chunks"] == 2 * 6
    assert "vlm" in sources(dataset)
    # 12-frame steps, 30-frame chunks: one answer per chunk caps the accuracy near 12 / 30.
    assert 0.3 < report["phase_frame_accuracy"] < 0.6
    assert set(report["vs_oracle"]["cameras"]) == {"external", "thermal", "tactile"}
    out = commands.run_dir(dataset, "vlm")
    assert json.loads((out / "report.json").read_text())["written"] is True
    assert (
        json.loads((out / "config.json").read_text())["label"]["chunking"]["frames_per_chunk"] == 30
    )
    with pytest.raises(DatasetError, match="exists; pass --overwrite"):
        commands.label_dataset(dataset, backend, LabelConfig(), progress=False)
    again = commands.label_dataset(dataset, backend, LabelConfig(), overwrite=True, progress=False)
    assert again["cached"] == again["chunks"] and again["asked"] == 0
    compared = commands.compare_sources(dataset, "oracle", "vlm")
    assert compared["frame_accuracy"] == report["vs_oracle"]["frame_accuracy"]
    fine = LabelConfig(chunking=ChunkConfig(frames_per_chunk=10, samples_per_chunk=5))
    finer = commands.label_dataset(dataset, backend, fine, source="fine", progress=False)
    assert finer["phase_frame_accuracy"] > 0.75  # shorter chunks, finer labels


def test_openai_run_over_http_decodes_video_and_writes(dataset):
    answer = {
        "phase": "approaching",
        "cameras": {"external": False, "thermal": True, "tactile": False},
        "summary": "moving above the batteries",
    }
    with ChatServer(lambda body, n: (200, json.dumps(answer))) as server:
        backend = OpenAIBackend(OpenAIConfig(base_url=server.url, model="test-vlm", concurrency=2))
        report = commands.label_dataset(dataset, backend, LabelConfig(), progress=False)
    assert report["written"] and report["asked"] == 12
    assert all(
        len([p for p in r["messages"][1]["content"] if p["type"] == "image_url"]) == 10
        for r in server.requests
    )
    labels = commands.dataset_labels(commands.open_reader(dataset), "vlm")
    assert all(np.array_equal(x, np.tile([0, 1, 0], (len(x), 1))) for x in labels.values())


def test_a_failing_server_writes_nothing(dataset):
    with ChatServer(lambda body, n: (500, "GPU fell off")) as server:
        config = OpenAIConfig(base_url=server.url, model="test-vlm", max_retries=1, backoff_s=0.001)
        with pytest.raises(LabelingError, match=r"12 of 12 chunks have no valid answer.*HTTP 500"):
            commands.label_dataset(dataset, OpenAIBackend(config), LabelConfig(), progress=False)
    assert "vlm" not in sources(dataset)
    report = json.loads((commands.run_dir(dataset, "vlm") / "report.json").read_text())
    assert report["written"] is False and len(report["failures"]) == 12


def test_perturb_is_reproducible_and_measured(dataset):
    first = commands.perturb_source(dataset, "oracle", "noisy", flip=0.1, shift_s=0.5, seed=1)
    noisy = commands.dataset_labels(commands.open_reader(dataset), "noisy")
    commands.perturb_source(dataset, "oracle", "noisy", 0.1, 0.5, seed=1, overwrite=True)
    again = commands.dataset_labels(commands.open_reader(dataset), "noisy")
    assert all(np.array_equal(noisy[e], again[e]) for e in noisy)
    assert first["shift_frames"] == 8 and 0.6 < first["vs_source"]["frame_accuracy"] < 0.95


def test_cli_verbs_and_their_errors(dataset, capsys):
    argv = [
        "label",
        "perturb",
        str(dataset),
        "--source",
        "oracle",
        "--flip",
        "0.2",
        "--out",
        "noisy",
    ]
    assert selvla(argv) == 0
    assert json.loads(capsys.readouterr().out)["out"] == "noisy"
    assert selvla(["label", "compare", str(dataset), "--ref", "oracle", "--hyp", "noisy"]) == 0
    assert "frame_accuracy" in capsys.readouterr().out
    assert selvla(["label", "compare", str(dataset), "--ref", "oracle", "--hyp", "nosiy"]) == 2
    assert "unknown label source 'nosiy'; did you mean 'noisy'?" in capsys.readouterr().err
    assert selvla(["label", "perturb", str(dataset), "--flip", "2", "--out", "bad"]) == 2
    assert "flip probability must lie in [0, 1]" in capsys.readouterr().err
    assert selvla(["label", "run", str(dataset), "--backend", "oracle", "--out", "chunked"]) == 0
    assert json.loads(capsys.readouterr().out)["written"] is True
    assert selvla(["label", "prompt", str(dataset), "--chunk-index", "1"]) == 0
    printed = capsys.readouterr().out
    assert "Task: Put the normal battery" in printed and "frames 30 to 59" in printed
    assert selvla(["label", "run", str(dataset / "nowhere"), "--backend", "oracle"]) == 2


def test_a_users_own_task_needs_its_workflow_file(tmp_path, capsys):
    toy = Path(__file__).parent / "golden" / "toy_workflow.yaml"
    mine = episode(0, length=90, workflow=load_workflow(toy), frames_per_step=18)
    write_dataset(tmp_path / "mine", [mine])
    argv = ["label", "run", str(tmp_path / "mine"), "--backend", "oracle"]
    assert selvla(argv) == 2
    assert "task 'toy_pick' has no shipped workflow" in capsys.readouterr().err
    assert selvla([*argv, "--workflow", str(toy)]) == 0
    assert "vlm" in sources(tmp_path / "mine")
