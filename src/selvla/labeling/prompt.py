"""Rendering the history-aware prompt of one chunk from the files in `prompts/` (paper appendix).

Owns the prompt's elements: role (system.txt), task, workflow definition, gripper action over the
chunk, action history (the previous chunks' summaries) and the four reasoning steps (user.txt).
Templates use `string.Template` ($name) so JSON braces in a user's template need no escaping.
It knows workflows and chunk inputs, not backends or datasets.
"""

import hashlib
import json
import string
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from selvla.core.constants import FPS
from selvla.core.errors import InvalidValueError
from selvla.labeling.chunking import ChunkInput
from selvla.labeling.workflow import Workflow

HISTORY_CHUNKS = 3
"""Summaries of the previous chunks shown in the prompt (paper: 3)."""


@dataclass(frozen=True)
class HistoryEntry:
    """What an earlier chunk of the episode contributed to the action history."""

    chunk_index: int
    start: int
    end: int
    phase: str | None
    summary: str


def read_template(name: str, folder: Path | None = None) -> string.Template:
    """A prompt template: `folder/name.txt` if given, else the shipped one."""
    if folder is not None:
        path = Path(folder) / f"{name}.txt"
        if not path.is_file():
            raise InvalidValueError(f"prompt template {path} does not exist")
        return string.Template(path.read_text())
    return string.Template(
        (resources.files("selvla.labeling") / "prompts" / f"{name}.txt").read_text()
    )


def _title(name: str) -> str:
    return name.replace("_", " ").capitalize()


def render_workflow(workflow: Workflow) -> str:
    """One numbered line per step: behaviour, gripper, movement, informative cameras."""
    lines = []
    for i, step in enumerate(workflow.steps, 1):
        cameras = ", ".join(step.cameras) if step.cameras else "none beyond the wrist camera"
        behaviour = step.behaviour.strip().rstrip(".") + "."
        lines.append(
            f"{i}. {_title(step.name)} phase: {behaviour} Gripper: {step.gripper}. "
            f"Movement: {step.movement}. Informative cameras: {cameras}."
        )
    return "\n".join(lines)


def render_history(history: list[HistoryEntry], fps: float = FPS) -> str:
    """The last `HISTORY_CHUNKS` entries, oldest first; a first chunk says so."""
    if not history:
        return "none, this is the first clip of the episode (the task starts in its first phase)."
    lines = []
    for entry in history[-HISTORY_CHUNKS:]:
        phase = _title(entry.phase) if entry.phase else "unknown (no valid answer)"
        lines.append(
            f"- clip {entry.chunk_index} ({entry.start / fps:.1f}-{entry.end / fps:.1f} s), "
            f"phase {phase}: {entry.summary}"
        )
    return "\n".join(lines)


class PromptBuilder:
    """Renders (system, user) for a chunk of an episode of one workflow.

    Args:
        workflow: the task's workflow.
        views: the cameras tiled in each image, left to right.
        template_dir: a folder with `system.txt` and `user.txt` replacing the shipped ones.
        fps: frame rate, for the times in the prompt.
        per_image: also ask for the phase of every image (`image_phases`), not only the clip's.
    """

    def __init__(
        self,
        workflow: Workflow,
        views: tuple[str, ...],
        template_dir: Path | None = None,
        fps: float = FPS,
        per_image: bool = False,
    ) -> None:
        self.workflow = workflow
        self.views = views
        self.fps = fps
        self.per_image = per_image
        self.system_template = read_template("system", template_dir)
        self.user_template = read_template("user", template_dir)
        horizontal = [s.name for s in workflow.steps if s.movement == "horizontal"]
        vertical = [s.name for s in workflow.steps if s.movement == "vertical"]
        self._fixed = {
            "task_description": workflow.description,
            "n_steps": str(len(workflow.steps)),
            "workflow": render_workflow(workflow),
            "views": " and ".join(views),
            "horizontal_phases": "/".join(_title(n) for n in dict.fromkeys(horizontal)) or "none",
            "vertical_phases": "/".join(_title(n) for n in dict.fromkeys(vertical)) or "none",
            "sequence": " → ".join(_title(n) for n in workflow.phase_names),
            "phase_names": ", ".join(workflow.distinct_phases),
            "camera_names": ", ".join(workflow.views),
        }

    def render(
        self, chunk: ChunkInput, task_prompt: str, history: list[HistoryEntry]
    ) -> tuple[str, str]:
        """The system and user text of `chunk`, given the episode's prompt and earlier answers."""
        values = {
            **self._fixed,
            "task_prompt": task_prompt.strip(),
            "k": str(len(chunk.frames)),
            "gripper": ", ".join(f"{g:.2f}" for g in chunk.gripper),
            "history": render_history(history, self.fps),
            "first_frame": str(chunk.start),
            "last_frame": str(chunk.end - 1),
            "seconds": f"{chunk.start / self.fps:.1f}-{chunk.end / self.fps:.1f}",
            "per_image_request": (
                f' Before "phase", give "image_phases": the phase shown in each of the '
                f"{len(chunk.frames)} images, in order, following the same strict order."
                if self.per_image
                else ""
            ),
        }
        try:
            system = self.system_template.substitute(values).strip()
            user = self.user_template.substitute(values).strip()
        except (KeyError, ValueError) as error:
            raise InvalidValueError(
                f"prompt template uses an unknown placeholder {error}; "
                f"known: {', '.join(sorted(values))}"
            ) from None
        return system, user


def prompt_hash(system: str, user: str, images: tuple[bytes, ...], schema: dict[str, Any]) -> str:
    """Identity of a request: text, images and schema (16 hex digits of SHA-256)."""
    digest = hashlib.sha256()
    for part in (system, user, json.dumps(schema, sort_keys=True)):
        digest.update(part.encode())
        digest.update(b"\0")
    for image in images:
        digest.update(hashlib.sha256(image).digest())
    return digest.hexdigest()[:16]
