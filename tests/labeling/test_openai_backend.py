"""The openai backend end to end against a real HTTP server on 127.0.0.1 started by the test."""

import base64
import json
import socket
import threading
import time

import numpy as np
import pytest
from chat_server import ChatServer

from selvla.core.errors import InvalidValueError
from selvla.labeling.backend import BackendError
from selvla.labeling.cache import ChunkCache
from selvla.labeling.chunking import ChunkConfig
from selvla.labeling.openai_backend import OpenAIBackend, OpenAIConfig
from selvla.labeling.pipeline import ChunkLabeler, LabelConfig, label_episodes

VALID = {
    "movement": "left",
    "gripper": "open",
    "visual_cues": "two cubes",
    "sequence_check": "first clip, approaching",
    "phase": "approaching",
    "cameras": {"external": True, "thermal": True, "tactile": False},
    "summary": "The arm moves left.",
}


def backend(url, **overrides):
    settings = {"base_url": url, "model": "test-vlm", "backoff_s": 0.001, "max_retries": 2}
    return OpenAIBackend(OpenAIConfig(**{**settings, **overrides}))


def labeler(toy_workflow, be, tmp_path, **overrides):
    config = LabelConfig(
        chunking=ChunkConfig(frames_per_chunk=30, samples_per_chunk=10), **overrides
    )
    return ChunkLabeler(
        be, {toy_workflow.task: toy_workflow}, config, ChunkCache(tmp_path / "c.jsonl")
    )


def a_request(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [60])
    lab = labeler(toy_workflow, backend("http://127.0.0.1:1/v1"), tmp_path)
    from selvla.labeling.chunking import build_chunk_inputs

    chunk = build_chunk_inputs(
        0,
        60,
        np.zeros(60),
        lab.config.chunking,
        {v: source.frames(0, v) for v in ("wrist", "external")},
    )[0]
    return lab.request(toy_workflow, chunk, "Pick the warm cube.", [])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_good_answer_and_the_request_on_the_wire(toy_workflow, make_source, tmp_path):
    request = a_request(toy_workflow, make_source, tmp_path)
    with ChatServer(lambda body, n: (200, json.dumps(VALID))) as server:
        text = backend(server.url).complete(request)
    assert json.loads(text) == VALID
    (sent,) = server.requests
    assert sent["model"] == "test-vlm" and sent["temperature"] == 0.0
    assert sent["messages"][0] == {"role": "system", "content": request.system}
    parts = sent["messages"][1]["content"]
    images = [p for p in parts if p["type"] == "image_url"]
    assert len(images) == 10 and parts[-1] == {"type": "text", "text": request.user}
    jpeg = base64.b64decode(images[0]["image_url"]["url"].removeprefix("data:image/jpeg;base64,"))
    assert jpeg[:2] == b"\xff\xd8"
    schema = sent["response_format"]["json_schema"]["schema"]
    assert schema["properties"]["phase"]["enum"] == list(toy_workflow.distinct_phases)


def test_429_and_500_are_retried_with_backoff(toy_workflow, make_source, tmp_path):
    request = a_request(toy_workflow, make_source, tmp_path)
    replies = [(429, "slow down"), (500, "oops"), (200, json.dumps(VALID))]
    with ChatServer(lambda body, n: replies[n]) as server:
        assert json.loads(backend(server.url).complete(request))["phase"] == "approaching"
    assert len(server.requests) == 3


def test_persistent_5xx_fails_after_the_retries(toy_workflow, make_source, tmp_path):
    request = a_request(toy_workflow, make_source, tmp_path)
    failing = pytest.raises(BackendError, match=r"HTTP 503 .* after 3 attempts")
    with ChatServer(lambda body, n: (503, "overloaded")) as server, failing as failure:
        backend(server.url).complete(request)
    assert failure.value.retryable and len(server.requests) == 3


def test_400_is_not_retried(toy_workflow, make_source, tmp_path):
    request = a_request(toy_workflow, make_source, tmp_path)
    failing = pytest.raises(BackendError, match=r"HTTP 400 .*too many images")
    with ChatServer(lambda body, n: (400, "too many images")) as server, failing as failure:
        backend(server.url).complete(request)
    assert not failure.value.retryable and len(server.requests) == 1


def test_a_slow_server_times_out(toy_workflow, make_source, tmp_path):
    request = a_request(toy_workflow, make_source, tmp_path)
    gave_up, second = threading.Event(), threading.Event()

    def script(body, n):
        if n == 1:
            second.set()
        gave_up.wait(30)  # answers only once the client has given up, however loaded the machine
        return 200, json.dumps(VALID)

    failing = pytest.raises(BackendError, match=r"no answer from .* within 0.2 s after 2 attempts")
    with ChatServer(script) as server:
        with failing:
            backend(server.url, timeout_s=0.2, max_retries=1).complete(request)
        gave_up.set()
        assert second.wait(30)  # the retry reached the server
    assert len(server.requests) == 2


def test_an_unreachable_server_is_named(toy_workflow, make_source, tmp_path):
    request = a_request(toy_workflow, make_source, tmp_path)
    url = f"http://127.0.0.1:{free_port()}/v1"
    with pytest.raises(BackendError, match=f"cannot reach {url}"):
        backend(url, max_retries=1).complete(request)
    with pytest.raises(BackendError, match="preflight failed: cannot reach"):
        backend(url, max_retries=0).preflight()


def test_preflight_names_the_served_models():
    with ChatServer(lambda body, n: (200, ""), models=("Qwen/Qwen3-VL-30B-A3B-Instruct",)) as s:
        backend(s.url, model="Qwen/Qwen3-VL-30B-A3B-Instruct").preflight()
        with pytest.raises(BackendError, match="did you mean 'Qwen/Qwen3-VL-30B-A3B-Instruct'"):
            backend(s.url, model="Qwen/Qwen3-VL-30B-A3B-Instruc").preflight()


def test_invalid_json_is_re_asked_with_a_correction(toy_workflow, make_source, tmp_path):
    """Through the pipeline: a bad answer is shown back to the model, the retry is used."""
    source = make_source(toy_workflow, [30])
    replies = ['{"phase": "approaching", "cameras": {', json.dumps(VALID)]
    with ChatServer(lambda body, n: (200, replies[min(n, 1)])) as server:
        (result,) = label_episodes(source, labeler(toy_workflow, backend(server.url), tmp_path))
    assert result.counts["invalid"] == 1 and result.counts["failed"] == 0
    retry = server.requests[1]["messages"]
    assert retry[2] == {"role": "assistant", "content": replies[0]}
    assert "Your answer was invalid: truncated JSON" in retry[3]["content"]
    assert result.labels[0].tolist() == [1, 1, 0]


def test_a_phase_outside_the_workflow_is_a_recorded_failure(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [60])
    outside = json.dumps({**VALID, "phase": "rotating"})
    with ChatServer(lambda body, n: (200, outside)) as server:
        lab = labeler(toy_workflow, backend(server.url), tmp_path, invalid_retries=1)
        (result,) = label_episodes(source, lab)
    assert result.counts["failed"] == 2 and result.counts["invalid"] == 4
    assert len(server.requests) == 4  # 2 chunks × (1 + 1 retry)
    assert all("phase 'rotating' is not in workflow 'toy_pick'" in e for _, e in result.failures)
    records = [json.loads(line) for line in (tmp_path / "c.jsonl").read_text().splitlines()]
    assert all(r["answer"] is None and "rotating" in r["error"] for r in records)


def test_http_failures_end_as_failures_not_labels(toy_workflow, make_source, tmp_path):
    from selvla.labeling.pipeline import LabelingError, check_failures, summarise

    source = make_source(toy_workflow, [30, 30])
    with ChatServer(lambda body, n: (500, "down")) as server:
        results = label_episodes(source, labeler(toy_workflow, backend(server.url), tmp_path))
    summary = summarise(results)
    assert summary["failed"] == 2 and "HTTP 500" in summary["failures"][0]["error"]
    with pytest.raises(LabelingError, match="2 of 2 chunks have no valid answer"):
        check_failures(summary, 0.0, "")


def test_concurrency_is_bounded(toy_workflow, make_source, tmp_path):
    """concurrency=2: two requests in flight at once, never three. Each request waits at a
    barrier of 2, which opens only while both are in flight (requests sent one at a time fail
    there after 30 s), and the peak in flight must be 2."""
    pair = threading.Barrier(2, timeout=30)
    active, peak, lock = [0], [0], threading.Lock()

    def script(body, n):
        with lock:
            active[0] += 1
            peak[0] = max(peak[0], active[0])
        try:
            pair.wait()
        except threading.BrokenBarrierError:
            return 500, "no second request in flight within 30 s"
        else:
            time.sleep(0.02)  # holds the pair: a third request, were there one, would show
            return 200, json.dumps(VALID)
        finally:
            with lock:
                active[0] -= 1

    source = make_source(toy_workflow, [30] * 6)  # one chunk each: 6 requests, 3 pairs
    with ChatServer(script) as server:
        results = label_episodes(
            source, labeler(toy_workflow, backend(server.url, concurrency=2), tmp_path)
        )
    assert len(results) == 6 and all(r.counts["failed"] == 0 for r in results)
    assert len(server.requests) == 6 and peak[0] == 2


def test_bad_configs():
    with pytest.raises(InvalidValueError, match="base_url"):
        OpenAIConfig(base_url="localhost:8000")
    with pytest.raises(InvalidValueError, match="concurrency"):
        OpenAIConfig(concurrency=0)
    with pytest.raises(InvalidValueError, match="response_format"):
        OpenAIConfig(response_format="json_schemas")
