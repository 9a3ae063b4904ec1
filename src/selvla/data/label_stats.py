"""How a dataset's action labels move against its states, per task.

A policy learns from labels that say, from the state it is in, where to go next. The expert's
demonstrations do: each label leads the arm by its tracking lag and moves smoothly. Labels made
for states a policy visited (DAgger, `selvla.eval.dagger`) need not: issue 11's first round had
labels that ran ahead of a slow policy and snapped back, and trained the policy into failure.
These statistics tell the two kinds apart before anything is trained on them:

- `lead`: |action − state| per arm joint (rad): how far the label is from where the arm is;
- `step`: |action_t − action_{t−1}| per arm joint within an episode (rad), and the share of
  steps over `JUMP_RAD`: how much the label moves from one frame to the next;
- `gripper`: the share of frames whose gripper label is open while the state's gripper is
  closed (and the reverse), with the phases the first kind falls in;
- `phases`: the share of frames in each phase.

Reads arrays only (a dataset's columns, or episodes in memory); knows nothing of the simulator.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np

from selvla.core.constants import ACTION, EPISODE_INDEX, OBS_STATE, PHASE, PHASES
from selvla.core.episode import Episode
from selvla.data.layout import JOINT_NAMES
from selvla.data.reader import DatasetReader

JUMP_RAD = 0.1
"""A label step larger than this (rad) on a joint counts as a jump: in the recipe's
demonstrations only the wrist's label moves this much, turning the valve (9 % of that task's
steps, at most 0.19 rad; ≤ 0.1 % of the battery and wire tasks' steps)."""

GRIPPER_CLOSED = 0.5
"""A gripper value at or above this is closed (`selvla.sim.robot.GRIPPER_THRESHOLD`)."""

ARM_JOINTS = JOINT_NAMES[:-1]


def _quantiles(values: np.ndarray) -> dict[str, float]:
    """Median, 99th percentile and maximum of float[N] (0 for an empty array)."""
    if values.size == 0:
        return {"median": 0.0, "p99": 0.0, "max": 0.0}
    median, p99 = np.quantile(values, [0.5, 0.99])
    return {"median": float(median), "p99": float(p99), "max": float(values.max())}


def label_statistics(
    state: np.ndarray, action: np.ndarray, phase: np.ndarray, episode: np.ndarray
) -> dict[str, Any]:
    """The statistics of one task's frames.

    Args:
        state: float[N, 7] joint angles (rad) + gripper.
        action: float[N, 7] target joint angles (rad) + gripper command, the labels.
        phase: int[N] indices into `PHASES`.
        episode: int[N] episode of each frame; an episode's frames are contiguous and in order.
    Returns:
        JSON-able dict: frames, episodes, phases (share per phase present), lead and step (per arm
        joint: median, p99, max; step also `jumps`, the share of steps over JUMP_RAD) and gripper.
    """
    lead = np.abs(action[:, :-1] - state[:, :-1])
    same_episode = episode[1:] == episode[:-1]
    step = np.abs(np.diff(action[:, :-1], axis=0))[same_episode]
    label_closed = action[:, -1] >= GRIPPER_CLOSED
    state_closed = state[:, -1] >= GRIPPER_CLOSED
    open_on_closed = ~label_closed & state_closed
    frames = len(state)

    def share(mask: np.ndarray) -> float:
        return float(mask.mean()) if mask.size else 0.0

    def by_phase(mask: np.ndarray) -> dict[str, float]:
        counts = np.bincount(phase[mask], minlength=len(PHASES))
        total = max(int(mask.sum()), 1)
        return {PHASES[i]: float(c / total) for i, c in enumerate(counts) if c}

    return {
        "frames": frames,
        "episodes": len(np.unique(episode)),
        "phases": by_phase(np.ones(frames, dtype=bool)),
        "lead": {name: _quantiles(lead[:, j]) for j, name in enumerate(ARM_JOINTS)},
        "step": {
            name: {**_quantiles(step[:, j]), "jumps": share(step[:, j] > JUMP_RAD)}
            for j, name in enumerate(ARM_JOINTS)
        },
        "gripper": {
            "open_label_closed_state": share(open_on_closed),
            "closed_label_open_state": share(label_closed & ~state_closed),
            "open_label_closed_state_phases": by_phase(open_on_closed),
        },
    }


def _per_task(
    tasks: Sequence[str],
    state: np.ndarray,
    action: np.ndarray,
    phase: np.ndarray,
    episode: np.ndarray,
) -> dict[str, dict[str, Any]]:
    """`label_statistics` of each task's frames; `tasks` names the task of each frame."""
    names = np.asarray(tasks)
    out = {}
    for task in dict.fromkeys(tasks):
        rows = names == task
        out[task] = label_statistics(state[rows], action[rows], phase[rows], episode[rows])
    return out


def dataset_label_statistics(reader: DatasetReader) -> dict[str, dict[str, Any]]:
    """Task name → `label_statistics` of a dataset's frames (its data table only, no video)."""
    episode = reader.column(EPISODE_INDEX)
    names = [reader.episodes[i].task_name for i in episode]
    columns = (reader.column(OBS_STATE), reader.column(ACTION), reader.column(PHASE))
    return _per_task(names, *columns, episode)


def episode_label_statistics(episodes: Sequence[Episode]) -> dict[str, dict[str, Any]]:
    """Task name → `label_statistics` of episodes in memory."""
    names = [e.task for e in episodes for _ in range(len(e))]
    index = np.concatenate([np.full(len(e), i) for i, e in enumerate(episodes)])
    state, action, phase = (
        np.concatenate([getattr(e, key) for e in episodes]) for key in ("state", "action", "phase")
    )
    return _per_task(names, state, action, phase, index)
