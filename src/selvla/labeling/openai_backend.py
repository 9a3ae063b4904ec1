"""Backend for any OpenAI-compatible chat-completions server (vLLM, SGLang, Ollama, llama.cpp).

Images travel as base64 JPEG data URLs; the answer schema as `response_format` (json_schema, or
json_object / none for servers without structured outputs). The `openai` client runs with its own
retries off, so this module owns the policy: a per-request timeout, exponential back-off with
jitter on timeouts, unreachable servers, HTTP 429 (honouring Retry-After) and 5xx, and no retry
on other 4xx, where asking again cannot help. Concurrency is bounded by the pipeline through
`max_concurrency`. It knows requests and HTTP, not workflows or datasets.
"""

import base64
import os
import random
import threading
import time
from dataclasses import dataclass
from typing import Any

from selvla.core.errors import InvalidValueError, check_name, closest_name
from selvla.labeling.backend import BackendError, ChunkRequest, correction_text

RESPONSE_FORMATS = ("json_schema", "json_object", "none")


@dataclass(frozen=True)
class OpenAIConfig:
    """How to reach the server.

    Attributes:
        base_url: e.g. "http://localhost:8000/v1" (vLLM), "http://localhost:11434/v1" (Ollama).
        model: the served model name, e.g. "Qwen/Qwen3-VL-30B-A3B-Instruct".
        api_key: sent as a bearer token; None reads OPENAI_API_KEY, else "EMPTY" (local servers).
        timeout_s: seconds one HTTP request may take.
        max_retries: extra attempts after a retryable failure.
        backoff_s: first back-off; doubles per retry, with jitter, capped by backoff_max_s.
        backoff_max_s: the cap, also applied to a server's Retry-After.
        concurrency: requests in flight at once.
        max_tokens: answer budget; the four reasoning lines and the JSON fit in ~400.
        temperature: 0 for reproducible labels.
        response_format: "json_schema" (structured outputs), "json_object", or "none".
    """

    base_url: str = "http://localhost:8000/v1"
    model: str = "Qwen/Qwen3-VL-30B-A3B-Instruct"
    api_key: str | None = None
    timeout_s: float = 120.0
    max_retries: int = 4
    backoff_s: float = 1.0
    backoff_max_s: float = 30.0
    concurrency: int = 8
    max_tokens: int = 1024
    temperature: float = 0.0
    response_format: str = "json_schema"

    def __post_init__(self) -> None:
        if not self.base_url.startswith(("http://", "https://")):
            raise InvalidValueError(
                f"base_url must start with http:// or https://, got {self.base_url!r}"
            )
        if not self.model:
            raise InvalidValueError("model must name the served model")
        if self.timeout_s <= 0:
            raise InvalidValueError(f"timeout_s must be > 0, got {self.timeout_s}")
        if self.max_retries < 0:
            raise InvalidValueError(f"max_retries must be ≥ 0, got {self.max_retries}")
        if self.backoff_s < 0 or self.backoff_max_s < 0:
            raise InvalidValueError("backoff_s and backoff_max_s must be ≥ 0")
        if self.concurrency < 1:
            raise InvalidValueError(f"concurrency must be ≥ 1, got {self.concurrency}")
        if self.max_tokens < 16:
            raise InvalidValueError(f"max_tokens must be ≥ 16, got {self.max_tokens}")
        if not 0 <= self.temperature <= 2:
            raise InvalidValueError(f"temperature must lie in [0, 2], got {self.temperature}")
        check_name("response_format", self.response_format, RESPONSE_FORMATS)


def build_messages(request: ChunkRequest) -> list[dict[str, Any]]:
    """Chat-completions messages: system text, then the K images and the user text.

    Earlier invalid answers follow as assistant turns, each answered by a correction.
    """
    images = [
        {
            "type": "image_url",
            "image_url": {"url": "data:image/jpeg;base64," + base64.b64encode(jpeg).decode()},
        }
        for jpeg in request.chunk.images
    ]
    messages: list[dict[str, Any]] = [
        {"role": "system", "content": request.system},
        {"role": "user", "content": [*images, {"type": "text", "text": request.user}]},
    ]
    for answer, error in request.corrections:
        messages.append({"role": "assistant", "content": answer})
        messages.append({"role": "user", "content": correction_text(error)})
    return messages


class OpenAIBackend:
    """`LabelBackend` over an OpenAI-compatible server."""

    name = "openai"
    needs_images = True

    def __init__(self, config: OpenAIConfig) -> None:
        self.config = config
        self.model = config.model
        self.max_concurrency = config.concurrency
        self._client: Any = None
        self._lock = threading.Lock()

    def _get_client(self) -> Any:
        with self._lock:
            if self._client is None:
                import openai  # lazy: half a second of import for commands that never call it

                api_key = self.config.api_key or os.environ.get("OPENAI_API_KEY") or "EMPTY"
                self._client = openai.OpenAI(
                    base_url=self.config.base_url,
                    api_key=api_key,
                    timeout=self.config.timeout_s,
                    max_retries=0,
                )
            return self._client

    def _response_format(self, request: ChunkRequest) -> dict[str, Any] | None:
        if self.config.response_format == "json_schema":
            return {
                "type": "json_schema",
                "json_schema": {"name": "chunk_label", "schema": request.schema, "strict": True},
            }
        if self.config.response_format == "json_object":
            return {"type": "json_object"}
        return None

    def _delay(self, attempt: int, retry_after: float | None) -> float:
        if retry_after is not None:
            return min(retry_after, self.config.backoff_max_s)
        base = min(self.config.backoff_s * 2**attempt, self.config.backoff_max_s)
        return base * random.uniform(0.5, 1.0)

    def _classify(self, error: Exception) -> tuple[str, bool, float | None]:
        """(message, retryable, Retry-After seconds) of a client exception."""
        import openai

        where = self.config.base_url
        if isinstance(error, openai.APITimeoutError):
            return f"no answer from {where} within {self.config.timeout_s:g} s", True, None
        if isinstance(error, openai.APIConnectionError):
            return f"cannot reach {where}: {error.__cause__ or error}", True, None
        if isinstance(error, openai.APIStatusError):
            status = error.status_code
            body = str(error.message)[:300]
            message = f"HTTP {status} from {where}: {body}"
            if status == 429 or status >= 500:
                retry_after = None
                header = error.response.headers.get("retry-after") if error.response else None
                if header:
                    try:
                        retry_after = float(header)
                    except ValueError:
                        retry_after = None
                return message, True, retry_after
            if status == 404:
                message += f" (is {self.config.model!r} the served model name?)"
            return message, False, None
        return f"{type(error).__name__}: {error}", False, None

    def preflight(self) -> None:
        """Check the server answers and serves `model`; list what it serves otherwise."""
        try:
            served = [m.id for m in self._get_client().models.list().data]
        except Exception as error:  # the client raises many kinds; all mean "cannot label"
            message, _, _ = self._classify(error)
            raise BackendError(f"preflight failed: {message}", retryable=False) from None
        if served and self.config.model not in served:
            hint = closest_name(self.config.model, served)
            did = f"; did you mean {hint!r}?" if hint else ""
            raise BackendError(
                f"{self.config.base_url} does not serve {self.config.model!r}{did} "
                f"served: {', '.join(served)}",
                retryable=False,
            )

    def complete(self, request: ChunkRequest) -> str:
        """The answer text; retries retryable failures, then raises `BackendError`."""
        client = self._get_client()
        kwargs: dict[str, Any] = {
            "model": self.config.model,
            "messages": build_messages(request),
            "max_tokens": self.config.max_tokens,
            "temperature": self.config.temperature,
        }
        response_format = self._response_format(request)
        if response_format is not None:
            kwargs["response_format"] = response_format
        failures: list[str] = []
        for attempt in range(self.config.max_retries + 1):
            try:
                response = client.chat.completions.create(**kwargs)
            except Exception as error:  # classified below; unknown kinds are not retried
                message, retryable, retry_after = self._classify(error)
                failures.append(message)
                if not retryable or attempt == self.config.max_retries:
                    tries = f" after {attempt + 1} attempts" if attempt else ""
                    raise BackendError(f"{message}{tries}", retryable=retryable) from None
                time.sleep(self._delay(attempt, retry_after))
                continue
            if not response.choices:
                raise BackendError(f"{self.config.base_url} answered with no choices")
            return response.choices[0].message.content or ""
        raise BackendError("; ".join(failures))  # unreachable: the loop returns or raises
