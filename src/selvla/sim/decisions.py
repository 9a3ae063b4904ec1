"""The decision map of the work cell: where each task's hidden variable decides the expert's action,
and which views show it there (`selvla sim decisions` → `results/decision_map.{json,png}`).

Owns three measurements, per task and per stage of the expert's plan (a phase that recurs for
the second object is a stage of its own), on paired layouts: the same seed run with the hidden
variable 0 and 1, which draws the same layout.

- **Action divergence**: the two experts' actions, aligned frame by frame within the stage, at
  the tool tip (mm, through forward kinematics) and per joint (rad). Once the experts have gone
  different ways it also measures where they are, not only what they decide.
- **The decision proper**: at the stage's start, the goal the expert computes against the goal
  the paired expert (the other hidden value) would compute from the very same world state (mm),
  and how far apart the two robots' states are at that start (mm at the tool). A stage
  *decides* where the goals differ (> `DEPENDS_MM`) while the states are the same
  (< `SAME_START_MM`): only a sensor can then tell the policy which way to go. Where the states
  already differ (the arm is above the bin, not the conveyor), the robot's own state tells.
- **Modality probe per stage**: a ridge classifier per view (and for the robot state) of the
  hidden variable, trained on the stage's frames of training seeds and scored on held-out
  seeds, on all its frames and on its first `START_FRAMES` (where the decision is taken); a
  view *shows* the hidden variable where it scores ≥ `SHOWS_ACCURACY` at the stage's start.
  Linear and cheap (16×16 pooled pixels and colour histograms), unlike the CNN of `selvla bench
  sim`, so a view it calls blind may still leak to a stronger learner; one it calls revealing
  does reveal.

A phase *needs* the task's deciding view where one of its stages decides and that view shows
the hidden variable there; the oracle camera rule must mark it, plus the paper's phases
(`PAPER_PHASES`). Knows nothing of datasets or models.
"""

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from selvla.core.constants import (
    ENV_OBS_AGENT_POS,
    ENV_OBS_PIXELS,
    INFO_PRIVILEGED_SIGNAL,
    INFO_STAGE_INDEX,
    ROUTED_VIEWS,
    VIEWS,
)
from selvla.sim.env import WorkCellEnv
from selvla.sim.joint_noise import JointNoise
from selvla.sim.kinematics import tcp_position
from selvla.sim.tasks import task_spec
from selvla.sim.tolerance import action_scale

DEPENDS_MM = 10.0
"""A stage's goal depends on the hidden variable when the paired goals differ by more (mm)."""
SAME_START_MM = 10.0
"""The paired robots start a stage from the same state when their tools are closer (mm)."""
SHOWS_ACCURACY = 0.9
"""A view shows the hidden variable in a stage when its held-out probe accuracy reaches this."""
PROBE_SEED_OFFSET = 10_000
"""Held-out probe seeds start here, far from the training seeds."""
PROBE_INPUTS = (*VIEWS, "state")
START_FRAMES = 3
"""Frames at a stage's start on which the decision is probed: later frames of a deciding stage
show its consequence (the arm already heading for the bin), not what decided it."""

PAPER_PHASES: dict[str, dict[str, tuple[str, ...]]] = {
    "battery_sorting": {"thermal": ("approaching", "adjusting")},
    "wire_selection": {"tactile": ("grasping", "lifting")},
    "valve_operation": {
        "thermal": ("approaching", "adjusting"),
        "tactile": ("grasping", "rotating"),
    },
}
"""Where the paper (section IV, appendix) puts each auxiliary view: thermal in battery sorting's
"detection and discrimination phases", tactile "upon grasping" the wire, and in valve operation
thermal "in the initial phase" and tactile "during valve rotation"."""


@dataclass
class Rollout:
    """One expert episode on a forced hidden value, frame by frame."""

    hidden: int
    signal: np.ndarray  # float32[T]: what the skill ceiling reads at each frame
    stage: np.ndarray  # int64[T]: the expert's stage of each frame
    world_stage: np.ndarray  # int64[T]: the world-state tracker's stage of each frame
    action: np.ndarray  # float32[T, 7]
    state: np.ndarray  # float32[T, 7]
    images: dict[str, np.ndarray]  # view → uint8[T, H, W, 3]
    goal_divergence_mm: dict[int, float] = field(default_factory=dict)
    """Stage index → |goal − the paired expert's goal from the same world| at the stage's start."""


def _counterfactual_mm(env: WorkCellEnv, twin: WorkCellEnv, stage: int) -> float:
    """How far the goal the expert has just computed for `stage` lies from the goal the twin's
    task (same layout, other hidden value) computes from this env's world state."""
    planned = twin.task.plan()[stage]
    if planned.goal is None:
        return 0.0
    other = np.asarray(planned.goal(env.model, env.data)[0], dtype=np.float64)
    return float(np.linalg.norm(env.expert.goal_pos - other) * 1000.0)


def expert_rollout(
    env: WorkCellEnv, seed: int, hidden: int | None = None, twin: WorkCellEnv | None = None
) -> Rollout:
    """Run the expert on `seed` with the hidden variable forced to `hidden` (None: the seed's
    own). With `twin` (an env of the same task), measure the counterfactual goal of every stage
    it starts."""
    observation, info = env.reset(seed=int(seed), options={"hidden_value": hidden})
    if twin is not None:
        twin.reset(seed=int(seed), options={"hidden_value": 1 - env.hidden_value})
    signal, stage, world, action, state = [], [], [], [], []
    images: dict[str, list[np.ndarray]] = {view: [] for view in env.views}
    divergence: dict[int, float] = {}
    while True:
        index = int(info[INFO_STAGE_INDEX])
        if twin is not None and index not in divergence:
            divergence[index] = _counterfactual_mm(env, twin, index)
        command = env.expert_action()
        signal.append(info[INFO_PRIVILEGED_SIGNAL])
        stage.append(index)
        world.append(env.world_phase.index)
        action.append(command)
        state.append(observation[ENV_OBS_AGENT_POS])
        for view in env.views:
            images[view].append(observation[ENV_OBS_PIXELS][view])
        observation, _, terminated, truncated, info = env.step(command)
        if terminated or truncated:
            break
    return Rollout(
        hidden=env.hidden_value,
        signal=np.array(signal, dtype=np.float32),
        stage=np.array(stage, dtype=np.int64),
        world_stage=np.array(world, dtype=np.int64),
        action=np.stack(action).astype(np.float32),
        state=np.stack(state).astype(np.float32),
        images={view: np.stack(frames) for view, frames in images.items()},
        goal_divergence_mm=divergence,
    )


def pair_divergence(a: Rollout, b: Rollout, stages: int) -> list[dict[str, float | None]]:
    """Per stage: the paired actions' divergence (mean over aligned frames; mm at the tool and
    max rad over the joints), the tools' distance at the stage's start (mm) and the mean
    counterfactual goal divergence of the two. None where a rollout never reached the stage."""
    tool = {id(r): tcp_position(r.action[:, :6]) for r in (a, b)}
    start_tool = {id(r): tcp_position(r.state[:, :6]) for r in (a, b)}
    rows: list[dict[str, float | None]] = []
    for index in range(stages):
        fa, fb = np.flatnonzero(a.stage == index), np.flatnonzero(b.stage == index)
        if not len(fa) or not len(fb):
            rows.append(dict.fromkeys(("action_mm", "action_rad", "start_mm", "goal_mm")))
            continue
        n = min(len(fa), len(fb))
        fa, fb = fa[:n], fb[:n]
        action_mm = np.linalg.norm(tool[id(a)][fa] - tool[id(b)][fb], axis=1) * 1000.0
        action_rad = np.abs(a.action[fa, :6] - b.action[fb, :6]).max(axis=1)
        start = start_tool[id(a)][fa[0]] - start_tool[id(b)][fb[0]]
        goals = [r.goal_divergence_mm.get(index) for r in (a, b)]
        known = [g for g in goals if g is not None]
        rows.append(
            {
                "action_mm": float(action_mm.mean()),
                "action_rad": float(action_rad.mean()),
                "start_mm": float(np.linalg.norm(start) * 1000.0),
                "goal_mm": float(np.mean(known)) if known else None,
            }
        )
    return rows


# --- the probe ---------------------------------------------------------------------------------
def probe_features(images: np.ndarray) -> np.ndarray:
    """uint8[N, H, W, 3] → float32[N, 16·16·3 + 3·16]: pooled pixels and colour histograms (the
    histograms see an imprint's size wherever it lies on the gel)."""
    n, h, w, _ = images.shape
    x = images.astype(np.float32) / 255.0
    pooled = x[:, : h // 16 * 16, : w // 16 * 16].reshape(n, 16, h // 16, 16, w // 16, 3)
    pooled = pooled.mean(axis=(2, 4)).reshape(n, -1)
    bins = np.minimum((x * 16).astype(np.int64), 15).reshape(n, -1, 3)
    histograms = np.stack(
        [np.stack([np.bincount(b[:, c], minlength=16) for c in range(3)]) for b in bins]
    ).reshape(n, -1) / float(h * w)
    return np.concatenate([pooled, histograms.astype(np.float32)], axis=1)


def state_features(state: np.ndarray) -> np.ndarray:
    """float32[N, 7] → float32[N, 14]: the state and its squares."""
    return np.concatenate([state, state**2], axis=1).astype(np.float32)


def ridge_accuracy(
    x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray
) -> float:
    """Held-out accuracy of a ridge classifier (standardised features, ±1 targets, dual form)."""
    mean, std = x_train.mean(axis=0), x_train.std(axis=0)
    std = np.where(std > 1e-6, std, 1.0)
    a = ((x_train - mean) / std).astype(np.float64)
    b = ((x_test - mean) / std).astype(np.float64)
    target = np.where(y_train > 0, 1.0, -1.0)
    ridge = 1.0 * a.shape[1] ** 0.5
    alpha = np.linalg.solve(a @ a.T + ridge * np.eye(len(a)), target)
    predicted = (b @ (a.T @ alpha)) > 0
    return float(np.mean(predicted == (y_test > 0)))


def _stage_inputs(
    rollouts: Iterable[Rollout], stage: int, first: int | None
) -> tuple[dict[str, np.ndarray], Any]:
    """Probe inputs (view or "state" → features) and labels of one stage's frames (its `first`
    frames only, unless None)."""
    parts: dict[str, list[np.ndarray]] = {name: [] for name in PROBE_INPUTS}
    labels: list[np.ndarray] = []
    for r in rollouts:
        frames = np.flatnonzero(r.stage == stage)[:first]
        if not len(frames):
            continue
        for view in VIEWS:
            parts[view].append(probe_features(r.images[view][frames]))
        parts["state"].append(state_features(r.state[frames]))
        labels.append(np.full(len(frames), r.hidden))
    if not labels:
        return {}, np.zeros(0)
    return {k: np.concatenate(v) for k, v in parts.items()}, np.concatenate(labels)


def stage_probe(
    train: list[Rollout], test: list[Rollout], stage: int, first: int | None = None
) -> dict[str, float | None]:
    """Held-out probe accuracy of every view (and the state) on one stage's frames (its `first`
    frames only, unless None)."""
    x_train, y_train = _stage_inputs(train, stage, first)
    x_test, y_test = _stage_inputs(test, stage, first)
    if not len(y_train) or not len(y_test) or len(set(y_train.tolist())) < 2:
        return dict.fromkeys(PROBE_INPUTS)
    return {
        name: ridge_accuracy(x_train[name], y_train, x_test[name], y_test) for name in PROBE_INPUTS
    }


# --- the map -----------------------------------------------------------------------------------
def _mean(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def stage_rows(task: str, pairs: list[tuple[Rollout, Rollout]]) -> list[dict[str, Any]]:
    """Per stage of the task's plan: the pairs' divergences averaged over seeds, and whether the
    stage decides (goals differ from the same start)."""
    phases = task_spec(task).phases
    per_pair = [pair_divergence(a, b, len(phases)) for a, b in pairs]
    rows = []
    for index, phase in enumerate(phases):
        row: dict[str, Any] = {"stage": index, "phase": phase}
        for key in ("action_mm", "action_rad", "start_mm", "goal_mm"):
            row[key] = _mean([p[index][key] for p in per_pair])
        row["decides"] = decides(row["goal_mm"], row["start_mm"])
        rows.append(row)
    return rows


def decides(goal_mm: float | None, start_mm: float | None) -> bool:
    """A stage decides where the paired goals differ (> `DEPENDS_MM`) from the same start
    (< `SAME_START_MM`): only a sensor can then tell which way to go."""
    return (
        goal_mm is not None
        and start_mm is not None
        and goal_mm > DEPENDS_MM
        and start_mm < SAME_START_MM
    )


def phase_summary(task: str, stages: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per phase name (what the oracle rule is keyed by): whether any of its stages decides,
    the views that show the hidden variable in a deciding stage, the views the rule must mark
    (the deciding view where it shows it, plus the paper's), and the current rule."""
    spec = task_spec(task)
    paper = PAPER_PHASES.get(task, {})
    summary: dict[str, dict[str, Any]] = {}
    for phase in dict.fromkeys(spec.phases):
        rows = [row for row in stages if row["phase"] == phase]
        deciding = [row for row in rows if row["decides"]]
        shows = sorted(
            {
                view
                for row in deciding
                for view in ROUTED_VIEWS
                if (row["probe_start"].get(view) or 0.0) >= SHOWS_ACCURACY
            }
        )
        needs = {spec.deciding_view} if spec.deciding_view in shows else set()
        needs |= {view for view, phases in paper.items() if phase in phases}
        summary[phase] = {
            "decides": bool(deciding),
            "shows": shows,
            "needs": sorted(needs, key=ROUTED_VIEWS.index),
            "oracle": list(spec.informative_views(phase)),
        }
    return summary


def rule_gaps(summary: dict[str, dict[str, Any]]) -> dict[str, list[str]]:
    """Phase → the views it needs that the oracle rule does not mark (empty: the rule covers
    the map)."""
    gaps = {p: [v for v in row["needs"] if v not in row["oracle"]] for p, row in summary.items()}
    return {phase: views for phase, views in gaps.items() if views}


def task_map(task: str, train_seeds: int, test_seeds: int, size: int) -> dict[str, Any]:
    """The decision map of one task from paired expert rollouts: `train_seeds` seeds from 0 and
    `test_seeds` held-out seeds from `PROBE_SEED_OFFSET`, both hidden values of each, rendered
    at `size` px for the probe."""
    env = WorkCellEnv(task, image_size=size, views=VIEWS)
    twin = WorkCellEnv(task, image_size=size, views=())
    try:
        splits: dict[str, list[tuple[Rollout, Rollout]]] = {}
        for split, seeds in (
            ("train", range(train_seeds)),
            ("test", range(PROBE_SEED_OFFSET, PROBE_SEED_OFFSET + test_seeds)),
        ):
            splits[split] = [
                (expert_rollout(env, s, 0, twin), expert_rollout(env, s, 1, twin)) for s in seeds
            ]
    finally:
        env.close()
        twin.close()
    stages = stage_rows(task, splits["train"] + splits["test"])
    train = [r for pair in splits["train"] for r in pair]
    test = [r for pair in splits["test"] for r in pair]
    for row in stages:
        row["probe"] = stage_probe(train, test, row["stage"])
        row["probe_start"] = stage_probe(train, test, row["stage"], START_FRAMES)
        row["shows"] = [
            name for name in PROBE_INPUTS if (row["probe_start"][name] or 0.0) >= SHOWS_ACCURACY
        ]
        row["frames"] = float(np.mean([np.sum(r.stage == row["stage"]) for r in train + test]))
    summary = phase_summary(task, stages)
    return {
        "deciding_view": task_spec(task).deciding_view,
        "paper_phases": {view: list(p) for view, p in PAPER_PHASES.get(task, {}).items()},
        "stages": stages,
        "phases": summary,
        "rule_gaps": rule_gaps(summary),
        "seeds": {"train": train_seeds, "test": test_seeds, "test_from": PROBE_SEED_OFFSET},
        "image_size": size,
    }


def recheck(decision_map: dict[str, Any]) -> dict[str, Any]:
    """The map with each task's phase summary and rule gaps recomputed from its measured stages
    against the current oracle rules (after a rule change: no new rollouts). The gaps found
    when the map was measured are kept as `rule_gaps_at_measurement`."""
    result = dict(decision_map)
    for task, entry in decision_map.items():
        if task.startswith("_"):
            continue
        summary = phase_summary(task, entry["stages"])
        result[task] = {
            **entry,
            "rule_gaps_at_measurement": entry.get("rule_gaps_at_measurement", entry["rule_gaps"]),
            "phases": summary,
            "rule_gaps": rule_gaps(summary),
        }
    return result


def thresholds() -> dict[str, float]:
    """The map's thresholds, recorded beside it."""
    return {
        "depends_mm": DEPENDS_MM,
        "same_start_mm": SAME_START_MM,
        "shows_accuracy": SHOWS_ACCURACY,
        "start_frames": START_FRAMES,
    }


# --- the world phase against the expert's ------------------------------------------------------
def _noisy_stages(env: WorkCellEnv, seed: int, noise: JointNoise) -> tuple[np.ndarray, np.ndarray]:
    """(expert stage, world stage) per frame of the expert driving with `noise` on its joints."""
    _, info = env.reset(seed=int(seed))
    expert, world = [], []
    while True:
        expert.append(int(info[INFO_STAGE_INDEX]))
        world.append(env.world_phase.index)
        _, _, terminated, truncated, info = env.step(noise(env.expert_action()))
        if terminated or truncated:
            return np.array(expert), np.array(world)


def world_phase_agreement(
    task: str, seeds: int, noise_seeds: int = 0, sigma: float = 0.05
) -> dict[str, Any]:
    """How often the world-state phase equals the expert's own on expert rollouts (`seeds`
    seeds from 0, no images): per frame, of the stage, of the phase name and of the oracle
    labels the two phases give. With `noise_seeds`, the same with iid joint noise `sigma` (in
    normalised action units) on the executed actions, where the expert's phase is itself only
    its stage machine's estimate."""
    spec = task_spec(task)
    labels = np.stack([spec.oracle_labels(p) for p in spec.phases])
    env = WorkCellEnv(task, views=())
    try:
        result = {}
        if seeds:
            clean = [expert_rollout(env, seed) for seed in range(seeds)]
            pairs = [(r.stage, r.world_stage) for r in clean]
            result["clean"] = _agreement(pairs, spec.phases, labels)
        if noise_seeds:
            scale = action_scale(env)
            noisy = [
                _noisy_stages(env, s, JointNoise(sigma, scale, np.random.default_rng(s)))
                for s in range(PROBE_SEED_OFFSET, PROBE_SEED_OFFSET + noise_seeds)
            ]
            result[f"joint_noise_{sigma}"] = _agreement(noisy, spec.phases, labels)
    finally:
        env.close()
    return result


def _agreement(
    pairs: list[tuple[np.ndarray, np.ndarray]], phases: tuple[str, ...], labels: np.ndarray
) -> dict[str, Any]:
    expert = np.concatenate([e for e, _ in pairs])
    world = np.concatenate([w for _, w in pairs])
    names = np.array(phases)
    per_episode = [float(np.mean(e == w)) for e, w in pairs]
    return {
        "episodes": len(pairs),
        "frames": len(expert),
        "stage": float(np.mean(expert == world)),
        "phase": float(np.mean(names[expert] == names[world])),
        "oracle_labels": float(np.mean(np.all(labels[expert] == labels[world], axis=1))),
        "worst_episode_stage": min(per_episode),
    }
