"""Where does a policy aim? Asked open loop, at the expert's own states.

A policy can take its task's decision (`selvla.eval.decision_probe`) and still miss the target:
it may head for where targets usually are and read this one only once the tool is over it. For
each seed the expert runs its layout once (`selvla.sim.decisions.expert_rollout`). At frames
`AIM_OFFSETS` into every stage, the policy is asked for a chunk from that frame's views, state
and prompt (with a fixed noise). Its *aim* is where its chunk's last joint targets put the tool
(`selvla.sim.kinematics.tcp_position`), against where the expert's own actions put it at the same
step, h ≤ the horizon steps ahead.

Per stage and offset, over the layouts: the aim error's RMS (mm) along world x and y, and the
correlation of the policy's aim with the expert's along each axis. Near 1, the policy follows
this layout's target; near 0 with an RMS near the expert's own spread, it aims where targets
usually are. The correlation is left out (None) where the expert's aims spread less than
`MIN_SPREAD_MM` (a fixed pose: nothing to follow).

Knows nothing of training or of closed-loop scoring; the policy is anything with
`predict_action_chunk` and a `config` (`selvla.model.Policy`).
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from selvla.core.errors import InvalidValueError
from selvla.eval.decision_probe import ask
from selvla.model import Policy
from selvla.sim.decisions import Rollout
from selvla.sim.kinematics import tcp_position
from selvla.sim.tasks import task_spec

AIM_OFFSETS = (0, 8)
"""Frames into a stage at which the policy is asked: as the stage starts, and half a chunk on."""

MIN_SPREAD_MM = 5.0
"""Below this standard deviation of the expert's aims along an axis, no correlation is given."""


@dataclass(frozen=True)
class AimQuery:
    """One frame at which a policy is asked where it is going.

    Attributes:
        rollout: the expert episode the frame belongs to.
        frame: the frame's index in it.
        stage: the expert's stage at that frame.
        offset: frames into the stage (one of the probe's offsets).
        own: float32[h, 7], the expert's next h actions from the frame (h ≤ the horizon).
    """

    rollout: Rollout
    frame: int
    stage: int
    offset: int
    own: np.ndarray


def aim_queries(
    rollouts: Sequence[Rollout], horizon: int, offsets: Sequence[int] = AIM_OFFSETS
) -> list[AimQuery]:
    """Every rollout's frame `offset` into each of its stages (one that lasts that long), with
    the expert's next actions up to `horizon`."""
    queries = []
    for rollout in rollouts:
        for stage in np.unique(rollout.stage):
            first = int(np.flatnonzero(rollout.stage == stage)[0])
            for offset in offsets:
                frame = first + offset
                if frame >= len(rollout.action) or rollout.stage[frame] != stage:
                    continue
                own = rollout.action[frame : frame + horizon]
                queries.append(AimQuery(rollout, frame, int(stage), int(offset), own))
    return queries


def _tool_at_end(actions: np.ndarray) -> np.ndarray:
    """float64[3]: where the joint targets of the last of `actions` [h, 7] put the tool (m)."""
    return tcp_position(actions[-1:, :6])[0]


def _correlation(policy: np.ndarray, expert: np.ndarray) -> float | None:
    """Pearson's r of the two aims along one axis (m); None where the expert's spread is below
    MIN_SPREAD_MM, or the policy's is zero."""
    if expert.std() * 1000.0 < MIN_SPREAD_MM or policy.std() == 0:
        return None
    return float(np.corrcoef(policy, expert)[0, 1])


def probe_aim(
    policy: Policy, task: str, queries: list[AimQuery], seed: int = 0
) -> list[dict[str, Any]]:
    """Ask `policy` at every query with a fixed noise (`seed`); per (stage, offset), in stage
    order: {"phase", "stage", "offset", "n", "rms_x_mm", "rms_y_mm", "r_x", "r_y",
    "spread_x_mm", "spread_y_mm"} (the spreads: the standard deviation of the expert's aims)."""
    if not queries:
        raise InvalidValueError(f"task {task!r}: no frame to ask the policy at")
    pairs = zip(ask(policy, task, queries, seed), queries, strict=True)
    aims = np.array([(_tool_at_end(c[: len(q.own)]), _tool_at_end(q.own)) for c, q in pairs])
    phases = task_spec(task).phases
    keys = np.array([(q.stage, q.offset) for q in queries])
    rows = []
    for stage, offset in sorted({(int(s), int(o)) for s, o in keys}):
        mine = (keys[:, 0] == stage) & (keys[:, 1] == offset)
        ours, experts = aims[mine, 0], aims[mine, 1]
        error = (ours - experts) * 1000.0
        row: dict[str, Any] = {
            "phase": phases[stage],
            "stage": stage,
            "offset": offset,
            "n": int(mine.sum()),
        }
        for i, axis in enumerate("xy"):
            row[f"rms_{axis}_mm"] = float(np.sqrt(np.mean(error[:, i] ** 2)))
            row[f"r_{axis}"] = _correlation(ours[:, i], experts[:, i])
            row[f"spread_{axis}_mm"] = float(experts[:, i].std() * 1000.0)
        rows.append(row)
    return rows
