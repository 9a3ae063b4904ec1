"""The pipeline end to end on in-memory episodes: oracle answers, history, resume, failures."""

import json
import threading
import warnings

import numpy as np
import pytest

from selvla.labeling.backend import BackendError
from selvla.labeling.cache import ChunkCache
from selvla.labeling.chunking import ChunkConfig
from selvla.labeling.oracle_backend import OracleBackend
from selvla.labeling.pipeline import ChunkLabeler, LabelConfig, label_episodes, summarise

STEPS_30 = np.repeat(np.arange(5), 30)  # five steps of 30 frames: chunk-aligned


class ScriptedBackend:
    """Answers each chunk with the truth of its first frame, records calls, can crash."""

    name = "scripted"
    needs_images = True
    max_concurrency = 1

    def __init__(self, source, workflow, model="m", crash_at=None, cameras_wrong=False):
        self.source, self.workflow, self.model = source, workflow, model
        self.crash_at, self.cameras_wrong = crash_at, cameras_wrong
        self.calls = []

    def preflight(self):
        return None

    def complete(self, request):
        chunk = request.chunk
        key = (chunk.episode_index, chunk.chunk_index)
        if key == self.crash_at:
            raise RuntimeError("power cut")
        self.calls.append((key, request))
        step = self.source.steps(chunk.episode_index)[chunk.start]
        phase = self.workflow.phase_names[step]
        active = set(self.workflow.steps[step].cameras)
        if self.cameras_wrong:
            active = set(self.workflow.views) - active
        cameras = {v: v in active for v in self.workflow.views}
        return json.dumps({"phase": phase, "cameras": cameras, "summary": f"saw {phase} {key}"})


def make_labeler(workflow, backend, path, **overrides):
    config = LabelConfig(chunking=ChunkConfig(), **overrides)
    return ChunkLabeler(backend, {workflow.task: workflow}, config, ChunkCache(path))


def test_oracle_backend_reproduces_chunk_aligned_phases(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [150, 150], given_steps=[STEPS_30, STEPS_30])
    oracle = OracleBackend(
        lambda e: source.column("annotation.phase", e), {"toy_pick": toy_workflow}
    )
    results = label_episodes(source, make_labeler(toy_workflow, oracle, tmp_path / "c.jsonl"))
    for result in results:
        assert np.array_equal(result.labels, toy_workflow.camera_labels(STEPS_30))
        assert np.array_equal(result.phases, source.column("annotation.phase", result.index))
        assert result.counts["phase_disagreements"] == result.counts["failed"] == 0
        # The toy's two "approaching" steps have different cameras; the oracle answers their
        # union, the rule of the decoded step differs once: counted, not hidden.
        assert result.counts["camera_disagreements"] == 1


def test_oracle_on_short_phases_stays_monotone(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [200, 300, 250], seed=3)
    oracle = OracleBackend(
        lambda e: source.column("annotation.phase", e), {"toy_pick": toy_workflow}
    )
    config = ChunkConfig(stride=10)
    labeler = ChunkLabeler(
        oracle, {"toy_pick": toy_workflow}, LabelConfig(chunking=config), ChunkCache(tmp_path / "c")
    )
    for result in label_episodes(source, labeler):
        truth = source.column("annotation.phase", result.index)
        assert result.labels.shape == (len(truth), 3) and result.phases[0] == truth[0]
        assert result.steps[0] == 0 and set(np.diff(result.steps)) <= {0, 1}
        assert np.mean(result.steps == source.steps(result.index)) > 0.6


def test_history_carries_the_previous_summaries(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [150], given_steps=[STEPS_30])
    backend = ScriptedBackend(source, toy_workflow)
    label_episodes(source, make_labeler(toy_workflow, backend, tmp_path / "c.jsonl"))
    users = [request.user for _, request in backend.calls]
    assert "this is the first clip" in users[0]
    assert "saw approaching (0, 0)" in users[1]
    assert "saw approaching (0, 0)" not in users[4]  # only the last 3 chunks
    assert "saw transporting (0, 2)" in users[4]
    assert all(len(request.chunk.images) == 10 for _, request in backend.calls)


def test_camera_answers_that_break_the_rule_are_counted(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [150], given_steps=[STEPS_30])
    backend = ScriptedBackend(source, toy_workflow, cameras_wrong=True)
    (result,) = label_episodes(source, make_labeler(toy_workflow, backend, tmp_path / "c.jsonl"))
    assert result.counts["camera_disagreements"] == 5
    assert np.array_equal(result.labels, toy_workflow.camera_labels(STEPS_30))  # the rule wins


@pytest.mark.filterwarnings("ignore:.*unreadable cache line")
def test_resume_after_a_crash_asks_only_the_missing_chunks(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [150, 150], given_steps=[STEPS_30, STEPS_30])
    cache = tmp_path / "c.jsonl"
    crashing = ScriptedBackend(source, toy_workflow, crash_at=(1, 2))
    with pytest.raises(RuntimeError, match="power cut"):
        label_episodes(source, make_labeler(toy_workflow, crashing, cache))
    assert len(crashing.calls) == 7  # episode 0 whole, episode 1 chunks 0 and 1
    with open(cache, "a") as f:
        f.write('{"episode_index": 1, "chunk_index": 2, "prompt_h')  # the crash's half line
    resumed = ScriptedBackend(source, toy_workflow)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = label_episodes(source, make_labeler(toy_workflow, resumed, cache))
    assert any("unreadable cache line" in str(w.message) for w in caught)
    assert [key for key, _ in resumed.calls] == [(1, 2), (1, 3), (1, 4)]
    assert sum(r.counts["cached"] for r in results) == 7
    fresh = ScriptedBackend(source, toy_workflow)
    reference = label_episodes(source, make_labeler(toy_workflow, fresh, tmp_path / "new.jsonl"))
    for a, b in zip(results, reference, strict=True):
        assert np.array_equal(a.labels, b.labels)
    again = ScriptedBackend(source, toy_workflow)
    label_episodes(source, make_labeler(toy_workflow, again, cache))
    assert again.calls == []  # everything cached now


def test_cache_is_keyed_by_model(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [60], given_steps=[STEPS_30[:60]])
    cache = tmp_path / "c.jsonl"
    label_episodes(source, make_labeler(toy_workflow, ScriptedBackend(source, toy_workflow), cache))
    other = ScriptedBackend(source, toy_workflow, model="other")
    label_episodes(source, make_labeler(toy_workflow, other, cache))
    assert len(other.calls) == 2


def test_failed_chunks_are_retried_on_rerun(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [60], given_steps=[STEPS_30[:60]])

    class Down(ScriptedBackend):
        def complete(self, request):
            raise BackendError("server down")

    cache = tmp_path / "c.jsonl"
    (failed,) = label_episodes(
        source, make_labeler(toy_workflow, Down(source, toy_workflow), cache)
    )
    assert failed.counts["failed"] == 2 and failed.failures[0][1] == "scripted backend: server down"
    assert summarise([failed])["failures"][0]["chunk_index"] == 0
    up = ScriptedBackend(source, toy_workflow)
    (result,) = label_episodes(source, make_labeler(toy_workflow, up, cache))
    assert len(up.calls) == 2 and result.counts["failed"] == 0


def test_oracle_refuses_a_phase_outside_the_workflow(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [60])
    rotating = {0: np.full(60, 7)}  # PHASES[7] = "rotating"
    oracle = OracleBackend(lambda e: rotating[e], {"toy_pick": toy_workflow})
    (result,) = label_episodes(source, make_labeler(toy_workflow, oracle, tmp_path / "c.jsonl"))
    assert result.counts["failed"] == 2
    assert "annotated phase 'rotating' is not in workflow 'toy_pick'" in result.failures[0][1]


def test_a_crash_with_concurrency_drops_the_queued_episodes(toy_workflow, make_source, tmp_path):
    source = make_source(toy_workflow, [60] * 20, given_steps=[STEPS_30[:60]] * 20)
    crashed = threading.Event()
    started = set()

    class Gated(ScriptedBackend):
        """Two episodes at a time; every chunk but the crashing one waits for the crash to
        reach the caller, so nothing runs on while the pipeline reacts to it."""

        max_concurrency = 2

        def complete(self, request):
            key = (request.chunk.episode_index, request.chunk.chunk_index)
            started.add(key[0])
            if key != self.crash_at:
                assert crashed.wait(30)
            return super().complete(request)

    backend = Gated(source, toy_workflow, crash_at=(0, 0))  # the result waited on first
    before = set(threading.enumerate())
    with pytest.raises(RuntimeError, match="power cut"):
        label_episodes(source, make_labeler(toy_workflow, backend, tmp_path / "c.jsonl"))
    crashed.set()
    for worker in set(threading.enumerate()) - before:  # the pool's: let them run out
        worker.join(30)
        assert not worker.is_alive()
    # The crashed episode and at most one more per worker, each blocked in its first chunk
    # until the crash reached the caller (which ones is a race between the workers and the
    # queue's drain): the other queued episodes never start.
    assert 0 in started and len(started) <= 3
    assert len(backend.calls) <= 4  # of 40 chunks


def test_per_image_phases_resolve_phases_shorter_than_a_chunk(toy_workflow, make_source, tmp_path):
    steps = np.repeat(np.arange(5), [40, 9, 50, 9, 42])  # 9-frame phases inside 30-frame chunks
    source = make_source(toy_workflow, [150], given_steps=[steps])
    oracle = OracleBackend(
        lambda e: source.column("annotation.phase", e), {"toy_pick": toy_workflow}
    )
    accuracy = {}
    for per_image in (False, True):
        config = LabelConfig(per_image_phases=per_image)
        cache = ChunkCache(tmp_path / f"{per_image}.jsonl")
        labeler = ChunkLabeler(oracle, {"toy_pick": toy_workflow}, config, cache)
        (result,) = label_episodes(source, labeler)
        assert result.steps[0] == 0 and set(np.diff(result.steps)) <= {0, 1}
        accuracy[per_image] = np.mean(result.steps == steps)
    assert accuracy[True] > 0.95 > accuracy[False]
    records = [json.loads(x) for x in (tmp_path / "True.jsonl").read_text().splitlines()]
    assert all(len(r["answer"]["image_phases"]) == len(r["frames"]) for r in records)
