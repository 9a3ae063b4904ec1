"""The one small interface every VLM backend implements, and the request it answers.

A backend turns a rendered request (system text, user text, K JPEG images, answer schema) into
the model's raw answer text. Validation, retries on invalid answers, caching and decoding live in
the pipeline, so a backend is only transport. It knows nothing of datasets or workflows.
"""

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from selvla.core.errors import SelvlaError
from selvla.labeling.chunking import ChunkInput


class BackendError(SelvlaError):
    """A backend could not produce an answer (unreachable, timed out, HTTP error...).

    `retryable` is False when asking again cannot help (HTTP 400, a bad model name).
    """

    def __init__(self, message: str, retryable: bool = True) -> None:
        super().__init__(message)
        self.retryable = retryable


@dataclass(frozen=True)
class ChunkRequest:
    """Everything a backend needs for one chunk.

    Attributes:
        chunk: the chunk's frames, images and gripper values.
        task: the workflow's task name.
        system, user: the rendered prompt.
        schema: JSON schema the answer must follow.
        key: prompt hash (text, images, schema); with the model it keys the cache.
        corrections: earlier (invalid answer, why it was invalid) pairs for this request, so a
            retry shows the model its mistake instead of asking the same question again.
    """

    chunk: ChunkInput
    task: str
    system: str
    user: str
    schema: dict[str, Any]
    key: str
    corrections: tuple[tuple[str, str], ...] = field(default=())


@runtime_checkable
class LabelBackend(Protocol):
    """A VLM that answers chunk requests.

    Attributes:
        name: backend kind ("openai", "transformers", "oracle").
        model: model identity; part of the cache key.
        needs_images: False lets the pipeline skip decoding video (the oracle reads phases).
        max_concurrency: requests the backend may serve at once.
    """

    name: str
    model: str
    needs_images: bool
    max_concurrency: int

    def preflight(self) -> None:
        """Fail early with a clear message when the backend cannot work (server down...)."""

    def complete(self, request: ChunkRequest) -> str:
        """The model's raw answer text; raise `BackendError` when there is none."""
        ...


def correction_text(error: str) -> str:
    """What a retry tells the model about its invalid answer."""
    return (
        f"Your answer was invalid: {error}. Answer again with only the JSON object, "
        "using exactly the keys, phase names and camera names given."
    )
