"""Backend running Qwen3-VL locally through `transformers` (the optional `vlm` extra, a GPU).

`transformers` and the weights load on the first request, never at import, so the package works
without them. There is no constrained decoding here: the pipeline's parser and its retries with
corrections do the validation. It knows requests and Qwen3-VL's chat format, not workflows.
"""

import io
import threading
from dataclasses import dataclass
from typing import Any

from PIL import Image

from selvla.core.errors import InvalidValueError
from selvla.labeling.backend import BackendError, ChunkRequest, correction_text


@dataclass(frozen=True)
class TransformersConfig:
    """Local model settings.

    Attributes:
        model: a Hugging Face model id or a local folder holding Qwen3-VL weights.
        max_new_tokens: answer budget.
        device_map: passed to `from_pretrained` ("auto" spreads over the GPUs).
        dtype: "auto", "bfloat16", "float16" or "float32".
    """

    model: str = "Qwen/Qwen3-VL-30B-A3B-Instruct"
    max_new_tokens: int = 1024
    device_map: str = "auto"
    dtype: str = "auto"

    def __post_init__(self) -> None:
        if not self.model:
            raise InvalidValueError("model must name a Qwen3-VL checkpoint")
        if self.max_new_tokens < 16:
            raise InvalidValueError(f"max_new_tokens must be ≥ 16, got {self.max_new_tokens}")
        if self.dtype not in ("auto", "bfloat16", "float16", "float32"):
            raise InvalidValueError(
                f"dtype must be auto, bfloat16, float16 or float32, got {self.dtype!r}"
            )


def build_messages(request: ChunkRequest) -> list[dict[str, Any]]:
    """Qwen3-VL chat messages: images as PIL images before the user text, as its card shows."""
    images = [
        {"type": "image", "image": Image.open(io.BytesIO(jpeg)).convert("RGB")}
        for jpeg in request.chunk.images
    ]
    messages: list[dict[str, Any]] = [
        {"role": "system", "content": [{"type": "text", "text": request.system}]},
        {"role": "user", "content": [*images, {"type": "text", "text": request.user}]},
    ]
    for answer, error in request.corrections:
        messages.append({"role": "assistant", "content": [{"type": "text", "text": answer}]})
        messages.append(
            {"role": "user", "content": [{"type": "text", "text": correction_text(error)}]}
        )
    return messages


class TransformersBackend:
    """`LabelBackend` generating with a local Qwen3-VL, one request at a time."""

    name = "transformers"
    needs_images = True
    max_concurrency = 1  # one model on the GPU; batching would need padding-aware prompts

    def __init__(self, config: TransformersConfig) -> None:
        self.config = config
        self.model = config.model
        self._loaded: tuple[Any, Any] | None = None
        self._lock = threading.Lock()

    def _load(self) -> tuple[Any, Any]:
        if self._loaded is None:
            try:
                import torch
                from transformers import AutoModelForImageTextToText, AutoProcessor
            except ImportError as error:
                raise BackendError(
                    f"the transformers backend needs `pip install 'selvla[vlm]'` ({error})",
                    retryable=False,
                ) from None
            dtype = (
                self.config.dtype
                if self.config.dtype == "auto"
                else getattr(torch, self.config.dtype)
            )
            try:
                processor = AutoProcessor.from_pretrained(self.config.model)
                model = AutoModelForImageTextToText.from_pretrained(
                    self.config.model, dtype=dtype, device_map=self.config.device_map
                )
            except OSError as error:
                raise BackendError(
                    f"cannot load {self.config.model!r}: {error}", retryable=False
                ) from None
            self._loaded = (processor, model.eval())
        return self._loaded

    def preflight(self) -> None:
        with self._lock:
            self._load()

    def complete(self, request: ChunkRequest) -> str:
        import torch

        with self._lock:
            processor, model = self._load()
            inputs = processor.apply_chat_template(
                build_messages(request),
                tokenize=True,
                add_generation_prompt=True,
                return_dict=True,
                return_tensors="pt",
            ).to(model.device)
            with torch.inference_mode():
                output = model.generate(
                    **inputs, max_new_tokens=self.config.max_new_tokens, do_sample=False
                )
            answer = output[:, inputs["input_ids"].shape[1] :]
            return str(processor.batch_decode(answer, skip_special_tokens=True)[0])
