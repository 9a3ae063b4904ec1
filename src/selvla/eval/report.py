"""Evaluation results: from episodes to the per-sub-task table, as JSON and Markdown.

Owns the summary (rates with Wilson intervals, per-task and overall averages, the long-horizon
chain k → P(sub-tasks 1..k all succeed), router agreement with the oracle, the phase each failed
episode ended in) and its rendering.
Knows nothing of envs or policies.
"""

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from selvla.core.constants import GRASP_OFFSET, PHASES, PLACES
from selvla.core.errors import InvalidValueError
from selvla.eval.rollout import TrialResult
from selvla.eval.wilson import rate_with_interval


def weight_agreement(weights: np.ndarray, oracle: np.ndarray) -> dict[str, float | None]:
    """How router weights [N, K-1] match oracle labels [N, K-1], over the N steps.

    top1_in_oracle: the view with the largest weight is one the oracle marks active (steps
    where the oracle marks none are skipped; None when it marks none at any step). mae: mean
    |w − label| over views and steps.
    """
    active = oracle.sum(axis=1) > 0
    top1 = oracle[np.arange(len(oracle)), weights.argmax(axis=1)] > 0.5
    return {
        "top1_in_oracle": float(top1[active].mean()) if active.any() else None,
        "mae": float(np.abs(weights - oracle).mean()),
        "steps": len(weights),
    }


def router_agreement(episodes: list[TrialResult]) -> dict[str, float | None] | None:
    """`weight_agreement` over every logged step of the routed episodes; None without a router."""
    routed = [e for e in episodes if len(e.weights) and np.isfinite(e.weights).all()]
    if not routed:
        return None
    return weight_agreement(
        np.concatenate([e.weights for e in routed]), np.concatenate([e.oracle for e in routed])
    )


def _all_done(episode: TrialResult, subtasks: tuple[str, ...]) -> bool:
    """Whether the episode succeeded at every one of `subtasks`."""
    return all(episode.subtask_success.get(s, False) for s in subtasks)


def final_phase(episode: TrialResult) -> str | None:
    """The phase logged at the episode's last step (under a learned policy the phase read from
    the world, which never goes back within a stage list); None for an episode without steps."""
    return PHASES[int(episode.phase[-1])] if len(episode.phase) else None


def failed_in(subtasks: tuple[str, ...], episodes: list[TrialResult]) -> dict[str, int]:
    """{phase: how many of the episodes that missed a sub-task ended in it}, most first: how far
    the failures got. Not why they failed: the world's phase also moves on when the gripper
    command changes against its stage, so a gripper opened in transit ends in "releasing". A
    phase that recurs in a task (the second battery's approach is "approaching" again) counts
    under the one name; the sub-task rates tell the rounds apart."""
    counts: dict[str, int] = {}
    for e in episodes:
        if not _all_done(e, subtasks):
            phase = final_phase(e) or "no steps"
            counts[phase] = counts.get(phase, 0) + 1
    return dict(sorted(counts.items(), key=lambda item: -item[1]))


GRASPING = PHASES.index("grasping")


@dataclass
class Grasp:
    """One grasp an episode attempted (`grasps`)."""

    held: bool
    """At some step of it both fingers touched an object the task grasps."""
    offset: dict[str, float] | None
    """The tool against the nearest grasp of the task's plan at the step the close began
    (`GRASP_OFFSET` names, mm and degrees); None from an env that does not report it."""


def grasps(episode: TrialResult) -> list[Grasp]:
    """Every grasp the episode attempted, in order.

    A grasp is a run of closed gripper steps that begins in the `grasping` phase (read from the
    world, which enters it when the gripper closes where the workflow grasps; the valve task's
    closed-gripper press is not a grasp); it held if at some step of the run both fingers
    touched an object the task grasps. Empty for an env that does not report its gripper.
    """
    closed, gripping, offsets = episode.gripper_closed, episode.gripping, episode.grasp_offset
    found: list[Grasp] = []
    in_grasp = False
    for t, is_closed in enumerate(closed):
        if is_closed and (t == 0 or not closed[t - 1]):
            in_grasp = bool(episode.phase[t] == GRASPING)
            if in_grasp:
                offset = (
                    dict(zip(GRASP_OFFSET, map(float, offsets[t]), strict=True))
                    if len(offsets)
                    else None
                )
                found.append(Grasp(False, offset))
        in_grasp = in_grasp and bool(is_closed)
        if in_grasp and gripping[t]:
            found[-1].held = True
    return found


def median_offsets(found: list[Grasp]) -> dict[str, float | int | None]:
    """The grasps' median offset: |along|, |across| and |yaw| as magnitudes, up signed (a close
    above the grasp point is positive); `n` grasps, the medians None when there are none."""
    rows = np.array([[g.offset[name] for name in GRASP_OFFSET] for g in found if g.offset])
    if not len(rows):
        return {"n": 0, **dict.fromkeys(GRASP_OFFSET)}
    signed = GRASP_OFFSET.index("up_mm")
    magnitudes = np.where(np.arange(len(GRASP_OFFSET)) == signed, rows, np.abs(rows))
    return {
        "n": len(rows),
        **dict(zip(GRASP_OFFSET, np.median(magnitudes, 0).tolist(), strict=True)),
    }


def grasp_summary(subtasks: tuple[str, ...], episodes: list[TrialResult]) -> dict[str, Any] | None:
    """How many grasps the episodes attempted and missed (`grasps`), how many of the failed
    episodes (a sub-task missed) missed one (why they failed, where `failed_in` says how far
    they got), and where the held and the missed grasps closed (`median_offsets`). None if no
    episode reports its gripper."""
    if not any(len(e.gripping) for e in episodes):
        return None
    found = [grasps(e) for e in episodes]
    held = [[g.held for g in f] for f in found]
    failed = [not _all_done(e, subtasks) for e in episodes]
    every = [g for f in found for g in f]
    return {
        "attempts": sum(len(h) for h in held),
        "missed": sum(h.count(False) for h in held),
        "episodes_with_a_miss": sum(False in h for h in held),
        "failed_episodes": sum(failed),
        "failed_with_a_miss": sum(f and False in h for f, h in zip(failed, held, strict=True)),
        "median_offset": {
            "held": median_offsets([g for g in every if g.held]),
            "missed": median_offsets([g for g in every if not g.held]),
        },
    }


def summarize_task(
    task: str, subtasks: tuple[str, ...], episodes: list[TrialResult]
) -> dict[str, Any]:
    """Success of every sub-task (Wilson 95%), the long-horizon chain P(1..k), router agreement,
    and the phase the failed episodes ended in (`failed_in`).

    Every episode must report every sub-task of the task's spec: a missing name is a mismatch
    between the spec and the env, never a silent failure.
    """
    for e in episodes:
        missing = [s for s in subtasks if s not in e.subtask_success]
        if missing:
            raise InvalidValueError(
                f"task {task!r}: episode seed {e.seed} reports sub-tasks "
                f"{sorted(e.subtask_success)}, not {missing}"
            )
    n = len(episodes)
    rates = {
        name: rate_with_interval(sum(e.subtask_success.get(name, False) for e in episodes), n)
        for name in subtasks
    }
    chain = [
        rate_with_interval(
            sum(_all_done(e, subtasks[: k + 1]) for e in episodes),
            n,
        )
        for k in range(len(subtasks))
    ]
    complete = sum(_all_done(e, subtasks) for e in episodes)
    return {
        "trials": n,
        "seeds": [e.seed for e in episodes],
        "subtasks": rates,
        "average": float(np.mean([r["rate"] for r in rates.values()])) if rates else 0.0,
        "task_success": rate_with_interval(complete, n),
        "chain": chain,
        "mean_steps": float(np.mean([e.steps for e in episodes])) if episodes else 0.0,
        "router": router_agreement(episodes),
        "failed_in": failed_in(subtasks, episodes),
        "grasps": grasp_summary(subtasks, episodes),
        "missed_places": missed_places(subtasks, episodes),
        "episodes": [
            {
                "seed": e.seed,
                "steps": e.steps,
                "subtask_success": e.subtask_success,
                "final_phase": final_phase(e),
                **({"grasps": [asdict(g) for g in grasps(e)]} if len(e.gripping) else {}),
                **({"progress": e.progress} if e.progress else {}),
                **({"places": e.places} if e.places else {}),
            }
            for e in episodes
        ],
    }


def missed_places(subtasks: tuple[str, ...], episodes: list[TrialResult]) -> dict[str, Any]:
    """Sub-task → {place (`PLACES`): episodes} where its object ended in the episodes that
    missed it (`TrialResult.places`): "other_target" is the other object's destination, the
    wrong decision; "held" and "elsewhere" are the skill's. Sub-tasks without places, or never
    missed, are left out."""
    counts: dict[str, dict[str, int]] = {}
    for e in episodes:
        for name in subtasks:
            if name in e.places and not e.subtask_success[name]:
                where = counts.setdefault(name, dict.fromkeys(PLACES, 0))
                where[e.places[name]] += 1
    return counts


def summarize(per_task: dict[str, dict[str, Any]]) -> dict[str, Any]:
    averages = [t["average"] for t in per_task.values()]
    return {
        "tasks": per_task,
        "overall": {
            "average": float(np.mean(averages)) if averages else 0.0,
            "std_over_tasks": float(np.std(averages, ddof=1)) if len(averages) > 1 else 0.0,
        },
    }


def format_rate(rate: dict[str, Any], sep: str = " ") -> str:
    """`rate_with_interval` output as "40% (4/10) [17, 69]", `sep` before the interval."""
    low, high = rate["ci95"]
    return (
        f"{100 * rate['rate']:.0f}% ({rate['successes']}/{rate['trials']}){sep}"
        f"[{100 * low:.0f}, {100 * high:.0f}]"
    )


def format_counts(counts: dict[str, int]) -> str:
    """{phase: episodes} as "rotating 7, pressing 2"."""
    return ", ".join(f"{phase} {n}" for phase, n in counts.items())


def to_markdown(results: dict[str, Any], title: str = "Closed-loop evaluation") -> str:
    """Sub-task success with Wilson 95% intervals, per task, plus averages."""
    lines = [f"## {title}", "", "| task | sub-task | success (k/n) [95% CI] |", "|---|---|---|"]
    for task, summary in results["tasks"].items():
        for name, rate in summary["subtasks"].items():
            lines.append(f"| {task} | {name} | {format_rate(rate)} |")
        lines.append(f"| {task} | **all sub-tasks** | {format_rate(summary['task_success'])} |")
        lines.append(f"| {task} | *average of sub-tasks* | {100 * summary['average']:.1f}% |")
    overall = results["overall"]
    lines += [
        "",
        f"Overall average sub-task success: **{100 * overall['average']:.1f}%** "
        f"(± {100 * overall['std_over_tasks']:.1f} over tasks).",
    ]
    routed = {t: s["router"] for t, s in results["tasks"].items() if s.get("router")}
    if routed:
        lines += ["", "| task | router top-1 in oracle | router MAE vs oracle | logged steps |"]
        lines.append("|---|---|---|---|")
        for task, r in routed.items():
            top1 = "—" if r["top1_in_oracle"] is None else f"{r['top1_in_oracle']:.2f}"
            lines.append(f"| {task} | {top1} | {r['mae']:.2f} | {r['steps']} |")
    failed = {t: s["failed_in"] for t, s in results["tasks"].items() if s.get("failed_in")}
    if failed:
        lines += ["", "| task | the phase each failed episode ended in |", "|---|---|"]
        for task, counts in failed.items():
            lines.append(f"| {task} | {format_counts(counts)} |")
    grasped = {t: s["grasps"] for t, s in results["tasks"].items() if s.get("grasps")}
    if grasped:
        lines += [
            "",
            "| task | grasps missed / attempted | failed episodes with a missed grasp |",
            "|---|---|---|",
        ]
        for task, g in grasped.items():
            lines.append(
                f"| {task} | {g['missed']} / {g['attempts']} | "
                f"{g['failed_with_a_miss']} / {g['failed_episodes']} |"
            )
    lines += _grasp_offset_table(grasped)
    missed = {t: s["missed_places"] for t, s in results["tasks"].items() if s.get("missed_places")}
    if missed:
        lines += ["", "| task | sub-task missed | where its object ended |", "|---|---|---|"]
        for task, per_subtask in missed.items():
            for name, where in per_subtask.items():
                ended = format_counts({place: n for place, n in where.items() if n})
                lines.append(f"| {task} | {name} | {ended} |")
    for task, summary in results["tasks"].items():
        lines += _progress_table(task, summary.get("episodes", []))
    return "\n".join(lines) + "\n"


def _grasp_offset_table(grasped: dict[str, dict[str, Any]]) -> list[str]:
    """Markdown lines: per task, the held and the missed grasps' median offsets; none if no
    grasp reported one."""
    rows = [
        (task, kind, medians)
        for task, g in grasped.items()
        for kind, medians in g.get("median_offset", {}).items()
        if medians["n"]
    ]
    if not rows:
        return []
    lines = [
        "",
        "Where the grasps closed (median; tool centre against the nearest grasp of the plan):",
        "",
        "| task | grasps | n | \\|along\\| mm | \\|across\\| mm | up mm | \\|yaw\\| ° |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, kind, m in rows:
        values = " | ".join(f"{m[name]:.1f}" for name in GRASP_OFFSET)
        lines.append(f"| {task} | {kind} | {m['n']} | {values} |")
    return lines


def _progress_table(task: str, episodes: list[dict[str, Any]]) -> list[str]:
    """Markdown lines: each failed episode's progress maxima (`TrialResult.progress`); none if
    the task reports no progress or no episode failed."""
    failed = [e for e in episodes if e.get("progress") and not all(e["subtask_success"].values())]
    if not failed:
        return []
    names = list(failed[0]["progress"])
    lines = [
        "",
        f"| {task}: failed episode | sub-tasks missed | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for e in failed:
        missed = ", ".join(k for k, ok in e["subtask_success"].items() if not ok)
        values = " | ".join(f"{e['progress'][n]:.2f}" for n in names)
        lines.append(f"| {e['seed']} | {missed} | {values} |")
    return lines
