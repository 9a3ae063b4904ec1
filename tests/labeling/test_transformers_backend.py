"""The transformers backend without weights: only its message construction is testable here."""

import io

import numpy as np
import pytest
from PIL import Image

from selvla.core.errors import InvalidValueError
from selvla.labeling.backend import ChunkRequest
from selvla.labeling.chunking import ChunkConfig, build_chunk_inputs
from selvla.labeling.transformers_backend import (
    TransformersBackend,
    TransformersConfig,
    build_messages,
)


def test_qwen_messages_carry_images_then_text_and_corrections():
    frames = {v: np.full((30, 8, 8, 3), 100, np.uint8) for v in ("wrist", "external")}
    chunk = build_chunk_inputs(0, 30, np.zeros(30), ChunkConfig(), frames)[0]
    request = ChunkRequest(chunk, "t", "SYSTEM", "USER", {}, "k", (("{bad", "truncated JSON"),))
    messages = build_messages(request)
    assert messages[0] == {"role": "system", "content": [{"type": "text", "text": "SYSTEM"}]}
    user = messages[1]["content"]
    assert [p["type"] for p in user] == ["image"] * 10 + ["text"]
    assert isinstance(user[0]["image"], Image.Image) and user[0]["image"].size == (16, 8)
    assert user[-1]["text"] == "USER"
    assert messages[2]["role"] == "assistant" and messages[2]["content"][0]["text"] == "{bad"
    assert "truncated JSON" in messages[3]["content"][0]["text"]
    assert Image.open(io.BytesIO(chunk.images[0])).format == "JPEG"


def test_import_is_lazy_and_config_checked():
    backend = TransformersBackend(TransformersConfig())
    assert backend.max_concurrency == 1 and backend.model == "Qwen/Qwen3-VL-30B-A3B-Instruct"
    with pytest.raises(InvalidValueError, match="dtype"):
        TransformersConfig(dtype="fp8")
