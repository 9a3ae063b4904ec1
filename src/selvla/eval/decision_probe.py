"""Does a policy take its task's decision? Asked open loop, where only a sensor can tell.

Closed-loop success mixes two things: whether the policy reads the hidden variable (which battery
is hot, which wire is thick) and whether it then manages the manipulation. This probe measures
the first alone. For each seed the expert runs the same layout twice, with the hidden variable
0 and 1 (`selvla.sim.decisions.expert_rollout`). At the start of every stage that *decides*
(`selvla.sim.decisions.decides`: the two experts' goals differ from the same robot state), the
two episodes differ only in what the views show, and the two experts' next actions go different
ways. The policy is asked for a chunk at each episode's first `START_FRAMES` frames of that stage
(its own views, state and prompt, with a fixed noise), and its decision is *correct* where the
chunk's tool-tip path lies closer to its own expert's next actions than to the twin expert's
(mean distance over the chunk, mm). A policy that ignores the deciding sensor scores about 50 %
(or all of one hidden value and none of the other); one that reads it, 100 %.

Knows nothing of training or of closed-loop scoring; the policy is anything with
`predict_action_chunk` and a `config` (`selvla.model.Policy`).
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from selvla.core.constants import ENV_OBS_AGENT_POS, ENV_OBS_PIXELS
from selvla.core.errors import InvalidValueError
from selvla.eval.rollout import obs_to_batch
from selvla.eval.wilson import rate_with_interval
from selvla.model import Policy
from selvla.sim.decisions import START_FRAMES, Rollout, decides, expert_rollout, pair_divergence
from selvla.sim.env import WorkCellEnv
from selvla.sim.kinematics import tcp_position
from selvla.sim.tasks import task_spec


@dataclass(frozen=True)
class DecisionQuery:
    """One frame at which a policy is asked to decide.

    Attributes:
        rollout: the episode the frame belongs to (its views, state and hidden value).
        frame: the frame's index in it.
        stage: the deciding stage.
        own: float32[h, 7], its own expert's next h actions (h ≤ the policy's horizon).
        other: float32[h, 7], the twin expert's next h actions from the aligned frame.
    """

    rollout: Rollout
    frame: int
    stage: int
    own: np.ndarray
    other: np.ndarray


def paired_rollouts(task: str, seeds: range, image_size: int) -> list[tuple[Rollout, Rollout]]:
    """The expert on every seed of `seeds` with the hidden variable 0 and 1, every view rendered
    at `image_size` px, the counterfactual goals measured (what `decides` reads)."""
    env = WorkCellEnv(task, image_size=image_size)
    twin = WorkCellEnv(task, image_size=image_size, views=())
    try:
        return [
            (expert_rollout(env, seed, 0, twin), expert_rollout(env, seed, 1, twin))
            for seed in seeds
        ]
    finally:
        env.close()
        twin.close()


def decision_queries(
    pairs: list[tuple[Rollout, Rollout]], stages: int, horizon: int
) -> list[DecisionQuery]:
    """Both episodes' first `START_FRAMES` frames of every stage that decides in their pair,
    each with the two experts' next actions (up to `horizon`, aligned frame by frame)."""
    queries = []
    for a, b in pairs:
        for stage, row in enumerate(pair_divergence(a, b, stages)):
            if not decides(row["goal_mm"], row["start_mm"]):
                continue
            frames = {id(r): np.flatnonzero(r.stage == stage) for r in (a, b)}
            for mine, twin in ((a, b), (b, a)):
                first_mine, first_twin = frames[id(mine)][0], frames[id(twin)][0]
                for k in range(START_FRAMES):
                    f, g = first_mine + k, first_twin + k
                    h = min(horizon, len(mine.action) - f, len(twin.action) - g)
                    own, other = mine.action[f : f + h], twin.action[g : g + h]
                    queries.append(DecisionQuery(mine, int(f), stage, own, other))
    return queries


class FrameQuery(Protocol):
    """A frame of an expert episode at which a policy is asked (`DecisionQuery`,
    `selvla.eval.aim_probe.AimQuery`): the policy's inputs are the episode's at that frame."""

    @property
    def rollout(self) -> Rollout: ...

    @property
    def frame(self) -> int: ...


def query_batch(queries: Sequence[FrameQuery], prompt: str) -> dict[str, Any]:
    """The batch contract of `queries` (every view the episodes rendered, the state, the prompt,
    the hidden variable and the previous action, which only the policies that read them use)."""
    views = tuple(queries[0].rollout.images)
    pixels = {v: np.stack([q.rollout.images[v][q.frame] for q in queries]) for v in views}
    state = np.stack([q.rollout.state[q.frame] for q in queries])
    previous = np.stack(
        [q.rollout.action[q.frame - 1] if q.frame else q.rollout.state[0] for q in queries]
    )
    hidden = np.array([q.rollout.signal[q.frame] for q in queries])
    obs = {ENV_OBS_PIXELS: pixels, ENV_OBS_AGENT_POS: state}
    rows = list(range(len(queries)))
    return obs_to_batch(obs, rows, [prompt] * len(queries), views, hidden, previous)


def ask(policy: Policy, task: str, queries: Sequence[FrameQuery], seed: int) -> np.ndarray:
    """float32[Q, H, A]: `policy`'s chunk at every query, sampled from a noise fixed by `seed`
    (the same queries and seed give the same chunks)."""
    config = policy.config
    generator = torch.Generator().manual_seed(seed)
    noise = torch.randn(len(queries), config.horizon, config.action_dim, generator=generator)
    chunks, _ = policy.predict_action_chunk(query_batch(queries, task_spec(task).prompt), noise)
    return chunks.numpy()


def path_mm(chunk: np.ndarray, reference: np.ndarray) -> float:
    """Mean tool-tip distance (mm) between the first len(reference) steps of `chunk` [H, 7] and
    `reference` [h, 7]."""
    h = len(reference)
    gap = tcp_position(chunk[:h, :6]) - tcp_position(reference[:, :6])
    return float(np.linalg.norm(gap, axis=1).mean() * 1000.0)


def probe_policy(
    policy: Policy, task: str, queries: list[DecisionQuery], seed: int = 0
) -> dict[str, Any]:
    """Ask `policy` at every query with a fixed noise (`seed`); the share of correct decisions,
    overall, per stage (with its phase) and per hidden value, each with a Wilson interval, and
    the mean distance (mm) of the chunks to their own and to the twin expert's actions."""
    if not queries:
        raise InvalidValueError(f"task {task!r}: no stage decides in these episodes")
    pairs = zip(ask(policy, task, queries, seed), queries, strict=True)
    own, other = np.array([(path_mm(c, q.own), path_mm(c, q.other)) for c, q in pairs]).T
    correct = own < other
    phases = task_spec(task).phases

    def rate(mask: np.ndarray) -> dict[str, Any]:
        return rate_with_interval(int(correct[mask].sum()), int(mask.sum()))

    stages = np.array([q.stage for q in queries])
    hidden = np.array([q.rollout.hidden for q in queries])
    return {
        "decisions": rate(np.ones(len(queries), dtype=bool)),
        "by_stage": {
            str(s): {"phase": phases[s], **rate(stages == s)} for s in sorted(set(stages.tolist()))
        },
        "by_hidden": {str(h): rate(hidden == h) for h in (0, 1)},
        "own_mm": float(own.mean()),
        "twin_mm": float(other.mean()),
    }
