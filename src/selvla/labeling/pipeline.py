"""The labeling pipeline: read → label → validate → write (LeRobot's annotation pipeline shape).

Per episode, chunk by chunk in time order (the prompt carries the previous chunks' summaries):
render the prompt, answer from the cache or the backend, validate the answer (re-asking with a
correction when invalid), then decode the phases monotonically over the episode and derive
per-frame camera labels from the workflow's rule. Episodes run concurrently, bounded by the
backend. Nothing is written unless the failures stay within the configured bound; every
failure and every disagreement is counted in the report.
It reads through a small `EpisodeSource` protocol (`selvla.data.DatasetReader` fits), so it knows
the dataset's columns, not its files, and knows backends only through `LabelBackend`.
"""

import hashlib
import json
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from selvla.core.constants import FPS, GRIPPER, OBS_STATE, PHASES
from selvla.core.errors import InvalidValueError, SelvlaError, check_name
from selvla.labeling.backend import BackendError, ChunkRequest, LabelBackend
from selvla.labeling.cache import ChunkCache
from selvla.labeling.chunking import (
    ChunkConfig,
    ChunkInput,
    build_chunk_inputs,
    chunk_bounds,
    frame_to_chunk,
)
from selvla.labeling.decoding import decode_phases
from selvla.labeling.prompt import HistoryEntry, PromptBuilder, prompt_hash
from selvla.labeling.schema import AnswerError, ChunkAnswer, answer_schema, parse_answer
from selvla.labeling.workflow import Workflow


class LabelingError(SelvlaError):
    """Too many chunks failed to label; nothing was written. The message lists the first ones."""


class EpisodeMeta(Protocol):
    index: int
    prompt: str
    task_name: str
    length: int


class EpisodeSource(Protocol):
    """What the pipeline reads: `selvla.data.DatasetReader` satisfies it."""

    @property
    def episodes(self) -> Sequence[EpisodeMeta]: ...

    def frames(self, episode_index: int, view: str) -> np.ndarray: ...

    def column(self, key: str, episode_index: int | None = None) -> np.ndarray: ...


@dataclass(frozen=True)
class LabelConfig:
    """How a labeling run behaves, beyond the backend.

    Attributes:
        chunking: chunk length, stride, samples, views, JPEG settings.
        invalid_retries: re-asks after an invalid answer (each shows the model its mistake).
        max_failed_fraction: above this fraction of failed chunks nothing is written.
        start_first: every episode starts in the workflow's first phase.
        template_dir: a folder with system.txt / user.txt replacing the shipped prompts.
        fps: frame rate for the times in prompts and reports.
        gripper_index: the gripper entry of `observation.state` (another robot's may differ).
        per_image_phases: also ask the phase of each of the K images and decode from those,
            not only from the clip's one phase (beyond the paper: labels resolve phases
            shorter than a chunk, at no extra requests).
    """

    chunking: ChunkConfig = field(default_factory=ChunkConfig)
    invalid_retries: int = 2
    max_failed_fraction: float = 0.0
    start_first: bool = True
    template_dir: Path | None = None
    fps: float = FPS
    gripper_index: int = GRIPPER
    per_image_phases: bool = False

    def __post_init__(self) -> None:
        if self.gripper_index < 0:
            raise InvalidValueError(f"gripper_index must be ≥ 0, got {self.gripper_index}")
        if self.invalid_retries < 0:
            raise InvalidValueError(f"invalid_retries must be ≥ 0, got {self.invalid_retries}")
        if not 0.0 <= self.max_failed_fraction <= 1.0:
            raise InvalidValueError(
                f"max_failed_fraction must lie in [0, 1], got {self.max_failed_fraction}"
            )
        if self.fps <= 0:
            raise InvalidValueError(f"fps must be > 0, got {self.fps}")

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["template_dir"] = str(self.template_dir) if self.template_dir else None
        return out


@dataclass(frozen=True)
class ChunkOutcome:
    """What asking for one chunk gave.

    Attributes:
        answer: the valid answer, or None when every attempt failed.
        error: why there is no answer (backend failure or the last invalid answer), else None.
        cached: the answer came from the cache; the backend was not asked.
        invalid: answers rejected as invalid (and re-asked with a correction).
    """

    answer: ChunkAnswer | None
    error: str | None
    cached: bool
    invalid: int


@dataclass
class EpisodeLabels:
    """The outcome of one episode.

    Attributes:
        index: episode index.
        labels: float32[T, V] per-frame camera labels (the workflow's rule on decoded phases).
        phases: int64[T] per-frame phase indices into core PHASES.
        steps: int64[T] per-frame workflow step (tells recurring phases apart).
        counts: chunks, cached, asked, invalid (answers rejected, then re-asked), failed,
            phase_disagreements (answers the decoder overruled), filled (failed chunks filled by
            decoding), camera_disagreements (chunks whose answered cameras differ from the rule).
        failures: (chunk index, message) of every chunk without a valid answer.
    """

    index: int
    labels: np.ndarray
    phases: np.ndarray
    steps: np.ndarray
    counts: dict[str, int]
    failures: list[tuple[int, str]]


def workflow_for(task_name: str, workflows: dict[str, Workflow]) -> Workflow:
    if task_name in workflows:
        return workflows[task_name]
    if len(workflows) == 1:
        return next(iter(workflows.values()))
    check_name("workflow for task", task_name, workflows)
    raise AssertionError  # check_name raised


class ChunkLabeler:
    """Answers the chunks of episodes; shared by the threads of one run.

    Args:
        backend: the VLM.
        workflows: task name → workflow (a single workflow serves every episode).
        config: the run's settings.
        cache: where every attempt is recorded and finished chunks are found again.
    """

    def __init__(
        self,
        backend: LabelBackend,
        workflows: dict[str, Workflow],
        config: LabelConfig,
        cache: ChunkCache,
    ) -> None:
        if not workflows:
            raise InvalidValueError("at least one workflow is needed")
        self.backend = backend
        self.workflows = workflows
        self.config = config
        self.cache = cache
        self._builders = {
            task: PromptBuilder(
                wf, config.chunking.views, config.template_dir, config.fps, config.per_image_phases
            )
            for task, wf in workflows.items()
        }
        self._schemas: dict[tuple[str, int | None], dict[str, Any]] = {}

    def _images(self, chunk: ChunkInput) -> int | None:
        """K when the answer lists a phase per image, else None."""
        return len(chunk.frames) if self.config.per_image_phases else None

    def _schema(self, workflow: Workflow, images: int | None) -> dict[str, Any]:
        key = (workflow.task, images)
        if key not in self._schemas:
            self._schemas[key] = answer_schema(workflow, images)
        return self._schemas[key]

    def request(
        self, workflow: Workflow, chunk: ChunkInput, prompt: str, history: list[HistoryEntry]
    ) -> ChunkRequest:
        """The rendered request of a chunk (the benchmark's 'ready request')."""
        system, user = self._builders[workflow.task].render(chunk, prompt, history)
        schema = self._schema(workflow, self._images(chunk))
        return ChunkRequest(
            chunk=chunk,
            task=workflow.task,
            system=system,
            user=user,
            schema=schema,
            key=prompt_hash(system, user, chunk.images, schema),
        )

    def answer(self, request: ChunkRequest, workflow: Workflow) -> ChunkOutcome:
        """The outcome of one request, from the cache or the backend; records the attempt."""
        chunk = request.chunk
        key = (chunk.episode_index, chunk.chunk_index, request.key, self.backend.model)
        cached = self.cache.get(key)
        if cached is not None:
            try:
                images = self._images(chunk)
                hit = parse_answer(json.dumps(cached["answer"]), workflow, images=images)
                return ChunkOutcome(hit, error=None, cached=True, invalid=0)
            except AnswerError:
                pass  # a cache written for another workflow version: ask again
        responses: list[str] = []
        error: str | None = None
        answer: ChunkAnswer | None = None
        invalid = 0
        started = time.perf_counter()
        for _ in range(self.config.invalid_retries + 1):
            try:
                text = self.backend.complete(request)
            except BackendError as failure:
                error = f"{self.backend.name} backend: {failure}"
                break
            responses.append(text)
            try:
                answer = parse_answer(text, workflow, images=self._images(chunk))
                error = None
                break
            except AnswerError as failure:
                invalid += 1
                error = f"invalid answer: {failure}"
                corrections = (*request.corrections, (text, str(failure)))
                request = replace(request, corrections=corrections)
        self.cache.append(
            {
                "episode_index": chunk.episode_index,
                "chunk_index": chunk.chunk_index,
                "prompt_hash": key[2],
                "model": self.backend.model,
                "backend": self.backend.name,
                "task": workflow.task,
                "start": chunk.start,
                "end": chunk.end,
                "frames": list(chunk.frames),
                "images_sha256": [hashlib.sha256(j).hexdigest()[:16] for j in chunk.images],
                "system": request.system,
                "user": request.user,
                "responses": responses,
                "answer": answer.to_json() if answer else None,
                "error": error,
                "latency_s": round(time.perf_counter() - started, 4),
                "time": time.time(),
            }
        )
        return ChunkOutcome(answer, error, cached=False, invalid=invalid)

    def label_episode(self, source: EpisodeSource, meta: EpisodeMeta) -> EpisodeLabels:
        """Label every chunk of one episode in order, decode, and derive per-frame labels."""
        workflow = workflow_for(meta.task_name, self.workflows)
        state = np.asarray(source.column(OBS_STATE, meta.index))
        if state.ndim != 2 or state.shape[1] <= self.config.gripper_index:
            raise InvalidValueError(
                f"episode {meta.index}: {OBS_STATE} is {list(state.shape)}, no gripper entry "
                f"{self.config.gripper_index}; set gripper_index"
            )
        frames = None
        if self.backend.needs_images:
            frames = {v: source.frames(meta.index, v) for v in self.config.chunking.views}
        chunks = build_chunk_inputs(
            meta.index,
            meta.length,
            state[:, self.config.gripper_index],
            self.config.chunking,
            frames,
        )
        history: list[HistoryEntry] = []
        phases: list[str | None] = []
        answers: list[ChunkAnswer | None] = []
        failures: list[tuple[int, str]] = []
        counts = dict.fromkeys(("chunks", "cached", "asked", "invalid", "failed"), 0)
        for chunk in chunks:
            request = self.request(workflow, chunk, meta.prompt, history)
            outcome = self.answer(request, workflow)
            answer = outcome.answer
            counts["chunks"] += 1
            counts["cached" if outcome.cached else "asked"] += 1
            counts["invalid"] += outcome.invalid
            if answer is None:
                counts["failed"] += 1
                failures.append((chunk.chunk_index, outcome.error or "no answer"))
            answers.append(answer)
            phases.append(answer.phase if answer else None)
            summary = answer.summary if answer else "no valid answer for this clip"
            history.append(
                HistoryEntry(chunk.chunk_index, chunk.start, chunk.end, phases[-1], summary)
            )
        owner = frame_to_chunk(meta.length, chunk_bounds(meta.length, self.config.chunking))
        names = workflow.phase_names
        if self.config.per_image_phases:
            evidence = image_evidence(chunks, answers, owner)
            decoded = decode_phases(evidence, workflow, None, self.config.start_first)
            counts["phase_disagreements"] = sum(
                1
                for chunk, a in zip(chunks, answers, strict=True)
                if a is not None
                for frame, p in zip(chunk.frames, a.image_phases, strict=True)
                if names[decoded.steps[frame]] != p
            )
        else:
            decoded = decode_phases(phases, workflow, owner, self.config.start_first)
            counts["phase_disagreements"] = decoded.disagreements
        counts["filled"] = sum(1 for a in answers if a is None)
        chunk_steps = [
            int(np.bincount(decoded.steps[owner == c]).argmax()) if np.any(owner == c) else -1
            for c in range(len(chunks))
        ]
        rule = workflow.camera_matrix()
        counts["camera_disagreements"] = sum(
            1
            for c, a in enumerate(answers)
            if a is not None
            and chunk_steps[c] >= 0
            and any(
                a.cameras[v] != bool(rule[chunk_steps[c], i]) for i, v in enumerate(workflow.views)
            )
        )
        frame_steps = decoded.steps
        phase_index = np.array([PHASES.index(n) for n in workflow.phase_names], np.int64)
        return EpisodeLabels(
            index=meta.index,
            labels=workflow.camera_labels(frame_steps),
            phases=phase_index[frame_steps],
            steps=frame_steps,
            counts=counts,
            failures=failures,
        )


def image_evidence(
    chunks: list[ChunkInput], answers: list[ChunkAnswer | None], owner: np.ndarray
) -> list[str | None]:
    """Per-frame phase evidence from per-image answers: each frame takes the phase of the
    nearest sampled image of the chunk that owns it (None where that chunk has no answer)."""
    evidence: list[str | None] = [None] * len(owner)
    for c, (chunk, answer) in enumerate(zip(chunks, answers, strict=True)):
        if answer is None:
            continue
        sampled = np.asarray(chunk.frames)
        for t in np.flatnonzero(owner == c):
            evidence[t] = answer.image_phases[int(np.abs(sampled - t).argmin())]
    return evidence


def label_episodes(
    source: EpisodeSource,
    labeler: ChunkLabeler,
    episodes: Sequence[int] | None = None,
    on_episode: Callable[[EpisodeLabels], None] | None = None,
) -> list[EpisodeLabels]:
    """Label episodes concurrently (bounded by the backend), results in episode order."""
    metas = list(source.episodes)
    if episodes is not None:
        known = {m.index: m for m in metas}
        for e in episodes:
            if e not in known:
                raise InvalidValueError(f"no episode {e} (episodes 0..{len(metas) - 1})")
        metas = [known[e] for e in episodes]
    if labeler.backend.needs_images and metas:
        # Decoding a view fills the reader's frame cache; do it once, before the threads race.
        for view in labeler.config.chunking.views:
            source.frames(metas[0].index, view)
        source.column(OBS_STATE, metas[0].index)
    lock = threading.Lock()

    def run(meta: EpisodeMeta) -> EpisodeLabels:
        result = labeler.label_episode(source, meta)
        if on_episode is not None:
            with lock:
                on_episode(result)
        return result

    workers = max(1, min(labeler.backend.max_concurrency, len(metas)))
    if workers == 1:
        return [run(m) for m in metas]
    pool = ThreadPoolExecutor(max_workers=workers)
    try:
        futures = [pool.submit(run, m) for m in metas]
        results = [f.result() for f in futures]
    except BaseException:
        # Ctrl-C or a failed episode: drop the queued episodes, lose only the chunks in flight.
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return results


def summarise(results: list[EpisodeLabels]) -> dict[str, Any]:
    """Totals over episodes and every failure, for the run report."""
    keys = results[0].counts.keys() if results else ()
    totals = {k: int(sum(r.counts[k] for r in results)) for k in keys}
    return {
        "episodes": len(results),
        "frames": int(sum(len(r.labels) for r in results)),
        **totals,
        "failures": [
            {"episode_index": r.index, "chunk_index": c, "error": e}
            for r in results
            for c, e in r.failures
        ],
    }


def check_failures(summary: dict[str, Any], max_failed_fraction: float, where: str) -> None:
    """Raise `LabelingError` when more chunks failed than allowed; the caller writes nothing."""
    failed, chunks = summary["failed"], summary["chunks"]
    if chunks and failed > max_failed_fraction * chunks:
        first = "; ".join(
            f"episode {f['episode_index']} chunk {f['chunk_index']}: {f['error']}"
            for f in summary["failures"][:3]
        )
        raise LabelingError(
            f"{failed} of {chunks} chunks have no valid answer (allowed: "
            f"{max_failed_fraction:.0%}); nothing written. First: {first}. {where}"
        )
