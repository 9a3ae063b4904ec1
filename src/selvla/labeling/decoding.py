"""Monotone decoding of chunk answers: the workflow's order is enforced over the whole episode.

Chunk answers are noisy and local; the workflow is strict (no skipping, no reversing). A Viterbi
pass finds the step sequence, advancing by at most one step at a time and never going back, that
agrees with the most answers. It runs over frames, each frame carrying the answer of the chunk
that owns it: a chunk-level pass could advance only one step per chunk and would fall behind
whenever phases are shorter than a chunk (the simulator's grasping lasts 8 frames, a chunk 30),
while at frame level a phase that no chunk named still gets its place, at the cost of a frame.
Chunks without a valid answer carry no evidence and are filled in by their neighbours.
It knows workflows, not backends.
"""

from dataclasses import dataclass

import numpy as np

from selvla.core.errors import InvalidValueError
from selvla.labeling.workflow import Workflow


@dataclass(frozen=True)
class Decoded:
    """The decoded steps of one episode and what decoding had to change.

    Attributes:
        steps: int64[T], the workflow step of every frame (of every chunk without `owner`).
        chunk_steps: int64[C], the step most of each chunk's frames got.
        disagreements: chunks whose valid answer names another phase than their decoded step.
        filled: chunks without a valid answer, labelled from their neighbours.
    """

    steps: np.ndarray
    chunk_steps: np.ndarray
    disagreements: int
    filled: int


def answer_scores(phases: list[str | None], workflow: Workflow) -> np.ndarray:
    """Evidence matrix float64[C, S]: 0 where the answer names step s's phase, -1 elsewhere.

    A chunk without an answer (None) scores 0 everywhere: no evidence either way.
    """
    names = workflow.phase_names
    scores = np.zeros((len(phases), len(names)))
    for c, phase in enumerate(phases):
        if phase is None:
            continue
        if phase not in names:
            raise InvalidValueError(
                f"chunk {c}: phase {phase!r} is not in workflow {workflow.task!r} "
                f"(valid: {', '.join(workflow.distinct_phases)})"
            )
        scores[c] = np.where(np.array(names) == phase, 0.0, -1.0)
    return scores


def monotone_viterbi(scores: np.ndarray, start_first: bool = True) -> np.ndarray:
    """The best path through scores float[C, S] that stays or advances one step per row.

    Args:
        scores: C × S evidence, higher is better.
        start_first: the first chunk is in step 0 (a demonstration starts at the beginning).
    Returns:
        int64[C], non-decreasing, consecutive differences in {0, 1}. Ties prefer the path that
        is further along, so a skipped step is placed as late as the evidence allows.
    """
    scores = np.asarray(scores, np.float64)
    if scores.ndim != 2 or scores.shape[1] == 0:
        raise InvalidValueError(f"scores must be float[C, S] with S ≥ 1, got {list(scores.shape)}")
    n_chunks, n_steps = scores.shape
    if n_chunks == 0:
        return np.zeros(0, np.int64)
    best = np.full(n_steps, -np.inf)
    if start_first:
        best[0] = scores[0, 0]
    else:
        best[:] = scores[0]
    advanced = np.zeros((n_chunks, n_steps), bool)
    for c in range(1, n_chunks):
        from_prev = np.concatenate([[-np.inf], best[:-1]])
        advanced[c] = from_prev >= best  # ties → advance
        best = np.maximum(best, from_prev) + scores[c]
    path = np.zeros(n_chunks, np.int64)
    path[-1] = n_steps - 1 - int(np.argmax(best[::-1]))
    for c in range(n_chunks - 1, 0, -1):
        path[c - 1] = path[c] - int(advanced[c, path[c]])
    return path


def decode_phases(
    phases: list[str | None],
    workflow: Workflow,
    owner: np.ndarray | None = None,
    start_first: bool = True,
) -> Decoded:
    """Decode one episode's chunk answers (phase names, None = no valid answer) into steps.

    Args:
        phases: C answers, in chunk order.
        workflow: the order to enforce.
        owner: int64[T], the chunk that labels each frame (`chunking.frame_to_chunk`); None
            decodes one step per chunk.
        start_first: the episode starts in the workflow's first step.
    """
    owner = np.arange(len(phases)) if owner is None else np.asarray(owner, np.int64)
    if owner.size and (owner.min() < 0 or owner.max() >= len(phases)):
        raise InvalidValueError(f"owner must index the {len(phases)} chunks")
    steps = monotone_viterbi(answer_scores(phases, workflow)[owner], start_first)
    chunk_steps = np.full(len(phases), -1, np.int64)
    for c in range(len(phases)):
        mine = steps[owner == c]
        if mine.size:
            chunk_steps[c] = np.bincount(mine).argmax()
    names = workflow.phase_names
    disagreements = sum(
        1
        for c, p in enumerate(phases)
        if p is not None and chunk_steps[c] >= 0 and names[chunk_steps[c]] != p
    )
    filled = sum(1 for p in phases if p is None)
    return Decoded(steps, chunk_steps, disagreements, filled)
