import os
from pathlib import Path

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.labeling.chunking import ChunkConfig, build_chunk_inputs
from selvla.labeling.prompt import HistoryEntry, PromptBuilder, prompt_hash

GOLDEN = Path(__file__).parent / "golden"


def _chunk(index=4):
    gripper = np.concatenate([np.zeros(125), np.linspace(0, 1, 175)])
    return build_chunk_inputs(7, 300, gripper, ChunkConfig(), None)[index]


def _history():
    return [
        HistoryEntry(0, 0, 30, "approaching", "The arm moves left above two cubes."),
        HistoryEntry(1, 30, 60, "approaching", "The arm keeps moving left, gripper open."),
        HistoryEntry(2, 60, 90, None, "no valid answer for this clip"),
        HistoryEntry(3, 90, 120, "grasping", "The arm lowers onto the right cube."),
    ]


def test_prompt_matches_golden_file(toy_workflow):
    """Any change of the shipped templates or the rendering shows up here, on purpose."""
    system, user = PromptBuilder(toy_workflow, ("wrist", "external")).render(
        _chunk(), "Pick the warm cube.", _history()
    )
    rendered = f"{system}\n=====\n{user}\n"
    golden = GOLDEN / "prompt_toy_chunk4.txt"
    if os.environ.get("SELVLA_UPDATE_GOLDEN"):
        golden.write_text(rendered)
    assert rendered == golden.read_text()


def test_prompt_holds_the_papers_elements(toy_workflow):
    system, user = PromptBuilder(toy_workflow, ("wrist", "external")).render(
        _chunk(), "Pick the warm cube.", _history()
    )
    assert system.startswith("Role: You are an expert who analyzes the robot's actions")
    for element in (
        "Task: Pick the warm cube.",
        "Gripper Action:",
        "Action History:",
        "Workflow Definition:",
        "1. Movement",
        "2. Gripper State",
        "3. Visual Cues",
        "4. Sequence Check",
    ):
        assert element in user
    assert "clip 0 " not in user  # only the last 3 chunks of history
    assert "clip 1 " in user and "unknown (no valid answer)" in user
    assert "Approaching → Grasping → Transporting → Releasing → Approaching" in user
    first = PromptBuilder(toy_workflow, ("wrist",)).render(_chunk(0), "p", [])[1]
    assert "this is the first clip" in first


def test_user_templates_and_their_errors(tmp_path, toy_workflow):
    (tmp_path / "system.txt").write_text("You label $camera_names.")
    (tmp_path / "user.txt").write_text('{"json": "braces stay"} $task_prompt')
    system, user = PromptBuilder(toy_workflow, ("wrist",), tmp_path).render(_chunk(), "go", [])
    assert system == "You label external, thermal, tactile."
    assert user == '{"json": "braces stay"} go'
    (tmp_path / "user.txt").write_text("$no_such_thing")
    with pytest.raises(InvalidValueError, match="unknown placeholder 'no_such_thing'"):
        PromptBuilder(toy_workflow, ("wrist",), tmp_path).render(_chunk(), "go", [])
    with pytest.raises(InvalidValueError, match="does not exist"):
        PromptBuilder(toy_workflow, ("wrist",), tmp_path / "nowhere")


def test_prompt_hash_changes_with_text_images_and_schema():
    base = prompt_hash("s", "u", (b"a",), {"x": 1})
    assert base == prompt_hash("s", "u", (b"a",), {"x": 1})
    assert (
        len(
            {
                base,
                prompt_hash("s", "u2", (b"a",), {"x": 1}),
                prompt_hash("s", "u", (b"b",), {"x": 1}),
                prompt_hash("s", "u", (b"a",), {"x": 2}),
            }
        )
        == 4
    )


def test_per_image_mode_asks_for_image_phases(toy_workflow):
    _, user = PromptBuilder(toy_workflow, ("wrist",), per_image=True).render(_chunk(), "p", [])
    assert user.endswith(
        'give "image_phases": the phase shown in each of the 10 images, in order, '
        "following the same strict order."
    )
    _, plain = PromptBuilder(toy_workflow, ("wrist",)).render(_chunk(), "p", [])
    assert "image_phases" not in plain and user.startswith(plain)
