"""The Table I report: from the study's payload to `results/table1.{json,md}` and the paper's
long-horizon figure.

Owns the table's column names, the baseline every preset is paired with, and the layout of the
markdown. The payload is plain JSON (see `selvla.study.table1.study_payload`), so a stored
`results/table1.json` renders again without rerunning anything.
"""

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from selvla.core import atomic
from selvla.core.bench import format_table, project_root, write_results
from selvla.eval.paired import paired_difference
from selvla.eval.report import format_rate, summarize
from selvla.study.pipeline import Pipeline

BASELINE = "static_multimodal"
"""The preset every other is compared with, trial by trial: the paper's static fusion."""
HEADERS = {
    "rgb_only": "w/o Multimodal",
    "static_multimodal": "w/ Multimodal",
    "router_wrist_state": "Router: Wrist + State",
    "router_external_prompt": "Router: Ext. + Prompt",
    "router_wrist_prompt": "Router: Wrist + Prompt",
    "router_wrist_prompt_no_labels": "Wrist + Prompt, no labels",
    "router_wrist_prompt_noisy_labels": "Wrist + Prompt, noisy labels",
    "router_wrist_prompt_sigmoid": "Wrist + Prompt, sigmoid",
    "privileged": "Ceiling: RGB + hidden variable",
    "privileged_router": "Ceiling: Router + hidden variable",
}


def preset_summary(per_task: dict[str, Any]) -> dict[str, Any]:
    """{"tasks", "average", "std_over_tasks"}: the evaluator's summary, flattened."""
    summary = summarize(per_task)
    return {"tasks": summary["tasks"], **summary["overall"]}


def trial_scores(pipeline: Pipeline, preset: str, tasks: tuple[str, ...]) -> dict[str, float]:
    """ "task/seed" → the share of that trial's sub-tasks done, from each task's results.json."""
    return eval_scores({task: pipeline.eval_dir(preset, task) / "results.json" for task in tasks})


def eval_scores(files: dict[str, Path]) -> dict[str, float]:
    """ "task/seed" → the share of that trial's sub-tasks done, from the results files that
    `selvla eval` wrote ({task: its results.json}; one file may hold several tasks)."""
    scores = {}
    for task, path in files.items():
        results = json.loads(path.read_text())
        for episode in results["tasks"][task]["episodes"]:
            done = list(episode["subtask_success"].values())
            scores[f"{task}/{episode['seed']}"] = sum(done) / len(done)
    return scores


def paired_with(
    pipeline: Pipeline, presets: list[str], tasks: tuple[str, ...], baseline: str
) -> dict[str, dict[str, Any]]:
    """Each preset's average sub-task success minus `baseline`'s, paired trial by trial (every
    preset is evaluated on the same seeds), with a bootstrap 95% interval: over all trials, and
    per task under "tasks". {} until the baseline is evaluated."""
    if baseline not in presets:
        return {}
    theirs = trial_scores(pipeline, baseline, tasks)
    paired = {}
    for preset in (p for p in presets if p != baseline):
        ours = trial_scores(pipeline, preset, tasks)
        paired[preset] = {
            **paired_difference(ours, theirs),
            "tasks": paired_by_task(ours, theirs, tasks),
        }
    return paired


def paired_by_task(
    ours: dict[str, float], theirs: dict[str, float], tasks: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """{task: `paired_difference` of the two "task/seed" score maps over that task's trials}."""

    def of_task(scores: dict[str, float], task: str) -> dict[str, float]:
        return {key: score for key, score in scores.items() if key.split("/")[0] == task}

    return {t: paired_difference(of_task(ours, t), of_task(theirs, t)) for t in tasks}


def write_outputs(payload: dict[str, Any]) -> None:
    """`results/table1.json`, `results/table1.md` and `results/long_horizon.png`, and the
    average success per preset and task printed to stderr."""
    write_results("table1", payload)
    results = project_root() / "results"
    atomic.write_text(results / "table1.md", to_markdown(payload))
    plot_long_horizon(payload, results / "long_horizon.png")
    rows = [
        [HEADERS.get(p, p), *[f"{100 * s['tasks'][t]['average']:.0f}%" for t in s["tasks"]],
         f"{100 * s['average']:.1f}%"]
        for p, s in payload["presets"].items()
    ]  # fmt: skip
    tasks = list(next(iter(payload["presets"].values()))["tasks"])
    print(format_table(["preset", *tasks, "average"], rows), file=sys.stderr)


def to_markdown(payload: dict[str, Any]) -> str:
    """The whole `results/table1.md`: success table, paired differences, router agreement,
    the open-loop probe and the stage times."""
    lines = ["# Table I in simulation: sub-task success per policy input", ""]
    if payload["reduced"]:
        lines += [f"> **{payload['note']}**", ""]
    if not payload["complete"]:
        lines += ["> Partial: the study is still running; presets missing below are pending.", ""]
    lines += success_markdown(payload["presets"], payload["protocol"])
    lines += paired_markdown(payload.get("paired_vs_static") or {}, list(payload["presets"]))
    lines += ceiling_markdown(payload.get("ceiling") or {})
    lines += paired_tasks_markdown(payload)
    lines += router_markdown(payload["presets"], payload.get("offline") or {})
    if payload.get("offline"):
        lines += offline_markdown(payload["offline"], payload["protocol"])
    lines += times_markdown(
        payload["stage_seconds"], payload.get("wall_clock_seconds"), payload.get("stage_commits"),
        payload.get("training_seconds_all_calls"),
    )  # fmt: skip
    lines.append("")
    return "\n".join(lines)


def success_markdown(presets: dict[str, Any], protocol: dict[str, Any]) -> list[str]:
    """The protocol in one sentence, then sub-task success per task and preset."""
    names = list(presets)
    tasks = list(next(iter(presets.values()))["tasks"])
    lines = [
        f"{protocol['episodes_per_task']} demonstrations per task, {protocol['trials_per_task']} "
        f"closed-loop trials per task on unseen seeds ({protocol['eval_seeds']}), "
        f"{protocol['train']['steps']} training steps per preset at batch "
        f"{protocol['train']['batch_size']}, {protocol['image_size']} px images. Cells: success "
        "rate (k/n) and Wilson 95% interval.",
        "",
        "| task | sub-task | " + " | ".join(HEADERS.get(n, n) for n in names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for task in tasks:
        for sub in presets[names[0]]["tasks"][task]["subtasks"]:
            cells = [
                format_rate(presets[n]["tasks"][task]["subtasks"][sub], sep="<br>") for n in names
            ]
            lines.append(f"| {task} | {sub} | " + " | ".join(cells) + " |")
        cells = [f"**{100 * presets[n]['tasks'][task]['average']:.1f}%**" for n in names]
        lines.append(f"| {task} | average | " + " | ".join(cells) + " |")
    cells = [
        f"**{100 * presets[n]['average']:.1f} ± {100 * presets[n]['std_over_tasks']:.1f}%**"
        for n in names
    ]
    lines.append("| **Average SR** | | " + " | ".join(cells) + " |")
    return lines


def _points(difference: dict[str, Any] | None) -> str:
    if difference is None:
        return "—"
    low, high = (100 * x for x in difference["ci95"])
    return f"{100 * difference['mean']:+.1f} [{low:+.1f}, {high:+.1f}]"


def paired_markdown(paired: dict[str, Any], names: list[str]) -> list[str]:
    """The last row of the success table, Δ vs the baseline paired by seed, and its legend."""
    if not paired:
        return []
    cells = [_points(paired.get(n)) for n in names]
    return [
        f"| **Δ vs {HEADERS[BASELINE]}, paired** | | " + " | ".join(cells) + " |",
        "",
        f"Δ: average sub-task success minus {HEADERS[BASELINE]}'s, in points, paired by "
        "evaluation seed (every preset meets the same layouts), with a bootstrap 95% "
        "interval over the trials.",
    ]


def ceiling_markdown(ceiling: dict[str, Any]) -> list[str]:
    """Whether the skill ceiling makes the study valid, task by task."""
    if not ceiling:
        return []
    per_task = ", ".join(f"{t} {100 * a:.1f} %" for t, a in ceiling["tasks"].items())
    verdict = (
        "the study is valid: at this skill, perception can decide success"
        if ceiling["valid"]
        else "**the study is not yet valid**: on a task below it, manipulation, not "
        "perception, limits success, and differences between presets there say little "
        "about sensor selection"
    )
    exceeded = "; ".join(
        f"on {task} by {', '.join(HEADERS.get(n, n) for n in names)}"
        for task, names in ceiling.get("exceeded_by", {}).items()
    )
    return [
        "",
        f"Skill ceiling ({HEADERS[ceiling['preset']]}, `{ceiling['preset']}`): {per_task}, "
        f"{100 * ceiling['average']:.1f} % on average. Against the bar of "
        f"{100 * ceiling['threshold']:.0f} % on every task, {verdict}."
        + (
            f" The ceiling is one trained policy, and it was exceeded {exceeded}: it is no "
            "upper bound there."
            if exceeded
            else ""
        ),
    ]


def paired_tasks_markdown(payload: dict[str, Any]) -> list[str]:
    """Per task, each preset minus static fusion (the paper's question) and minus the skill
    ceiling (what perception left to gain at this skill), paired by seed."""
    baselines = {"paired_vs_static": BASELINE}
    if ceiling := (payload.get("ceiling") or {}).get("preset"):
        baselines["paired_vs_ceiling"] = ceiling
    rows = []
    for preset in payload["presets"]:
        for key, baseline in baselines.items():
            difference = (payload.get(key) or {}).get(preset)
            if difference is None or "tasks" not in difference:  # older payloads: no tasks
                continue
            cells = [_points(d) for d in difference["tasks"].values()] + [_points(difference)]
            rows.append(f"| {HEADERS.get(preset, preset)} | {HEADERS.get(baseline, baseline)} | "
                        + " | ".join(cells) + " |")  # fmt: skip
    if not rows:
        return []
    tasks = list(next(iter(payload["presets"].values()))["tasks"])
    return [
        "",
        "Paired by evaluation seed, per task: each preset's average sub-task success minus that "
        "of the policy it is held against, in points, with a bootstrap 95% interval over the "
        "trials.",
        "",
        "| preset | minus | " + " | ".join(tasks) + " | average |",
        "|---|---|" + "---|" * (len(tasks) + 1),
        *rows,
    ]


def _top1(router: dict[str, Any] | None) -> str:
    if not router or router["top1_in_oracle"] is None:  # no router, or no active oracle view
        return "—"
    return f"{router['top1_in_oracle']:.2f}"


def router_markdown(presets: dict[str, Any], offline: dict[str, Any]) -> list[str]:
    """Router agreement with the oracle per routed preset and task, closed loop / held-out."""
    tasks = list(next(iter(presets.values()))["tasks"])
    routed = [n for n in presets if any(presets[n]["tasks"][t].get("router") for t in tasks)]
    if not routed:
        return []
    lines = [
        "",
        "Router agreement with the oracle labels: share of steps whose top-weighted view is "
        "one the oracle marks active. Closed loop, the oracle follows the phase read from the "
        "world state (`selvla.sim.world_phase`: what the gripper holds, object and valve "
        "poses); on the held-out demonstrations it follows the expert's own phase.",
        "",
        "| preset | " + " | ".join(f"{t} (closed loop / held-out)" for t in tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for n in routed:
        held = offline.get(n, {}).get("tasks", {})
        cells = [
            f"{_top1(presets[n]['tasks'][t].get('router'))} / "
            f"{_top1(held.get(t, {}).get('router'))}"
            for t in tasks
        ]
        lines.append(f"| {HEADERS.get(n, n)} | " + " | ".join(cells) + " |")
    return lines


def offline_markdown(offline: dict[str, Any], protocol: dict[str, Any]) -> list[str]:
    """The open-loop probe: mean chunk error per task and phase (lower is better), beside the
    share of the phase's frames where the oracle marks thermal / tactile active."""
    names = list(offline)
    lines = [
        "",
        "Open-loop action error on held-out demonstrations "
        f"({protocol.get('heldout_seeds', 'unseen seeds')}): RMS error of the sampled 16-step "
        "chunk against the expert's, in normalised action units, and (where the probe measured "
        "it) the RMS tool-tip distance of the predicted joint targets from the expert's in mm "
        "(lower is better; same noise for every policy). `thermal` / `tactile`: share of the "
        "phase's frames where the oracle marks that view active.",
        "",
        "| task | phase | thermal | tactile | "
        + " | ".join(HEADERS.get(n, n) for n in names)
        + " |",
        "|---|---|---|---|" + "---|" * len(names),
    ]
    first = offline[names[0]]["tasks"]
    for task, entry in first.items():
        for phase, stats in entry["phases"].items():
            share = stats["labels"]
            entries = [offline[n]["tasks"][task]["phases"][phase] for n in names]
            best = min(e["error"] for e in entries)
            cells = [_probe_cell(e, bold=e["error"] == best) for e in entries]
            lines.append(
                f"| {task} | {phase} ({stats['frames']}) | {share['thermal']:.2f} | "
                f"{share['tactile']:.2f} | " + " | ".join(cells) + " |"
            )
    cells = [_probe_cell(offline[n], bold=True) for n in names]
    lines.append("| **all** | | | | " + " | ".join(cells) + " |")
    return lines


def _probe_cell(entry: dict[str, Any], bold: bool) -> str:
    """`0.081 / 12 mm`: normalised chunk error, then tool-tip error (probes before it was
    measured have only the first)."""
    error = f"**{entry['error']:.3f}**" if bold else f"{entry['error']:.3f}"
    millimetres = entry.get("tool_tip_error_mm")
    return error if millimetres is None else f"{error} / {millimetres:.0f} mm"


def times_markdown(
    times: dict[str, float],
    wall: float | None,
    commits: dict[str, str | None] | None = None,
    all_calls: dict[str, float | None] | None = None,
) -> list[str]:
    """Seconds per stage and the commit that ran it (results from before commits were
    reported have none), a training's seconds over every call that trained it (when a resumed
    stage has them), their sum, and the study's wall clock when it is known."""
    commits, all_calls = commits or {}, all_calls or {}
    lines = ["", "Measured stage times (s): a stage's own call; a training resumed from an "
             "interruption also over every call that trained it.", "",
             "| stage | seconds | every call | commit |", "|---|---|---|---|"]  # fmt: skip
    for name, seconds in times.items():
        every = all_calls.get(name)
        shown = "" if every is None else f"{every:.0f}"
        lines.append(f"| {name} | {seconds:.0f} | {shown} | {_short(commits.get(name))} |")
    lines += ["", f"Sum of stage times: {sum(times.values()) / 3600:.2f} h."]
    if any(v is not None for v in all_calls.values()):
        every_call = {**times, **{k: v for k, v in all_calls.items() if v is not None}}
        lines += [f"With every call of the trainings that count them: "
                  f"{sum(every_call.values()) / 3600:.2f} h."]  # fmt: skip
    if wall is not None:
        lines += [
            f"Wall clock, first stage start to last stage end: {wall / 3600:.2f} h (invocations "
            "sharing the root may run stages side by side on the machine's cores; a study "
            "restored from its record spans the time between its sessions)."
        ]
    return lines


def _short(commit: str | None) -> str:
    """`7f6fe10` or `7f6fe10-dirty` (uncommitted changes); "" when unknown."""
    if not commit:
        return ""
    return commit[:7] + ("-dirty" if commit.endswith("-dirty") else "")


def plot_long_horizon(payload: dict[str, Any], path: Path) -> Path:
    """Success of sub-tasks 1..k (all of them) against k, one panel per task, one line per
    preset, with Wilson intervals: the paper's long-horizon figure."""
    presets = payload["presets"]
    tasks = list(next(iter(presets.values()))["tasks"])
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for name, summary in presets.items():
            chain = summary["tasks"][task]["chain"]
            k = np.arange(1, len(chain) + 1)
            rate = np.array([c["rate"] for c in chain])
            # Results stored before the Wilson bounds were exact at 0/n and n/n carry ~1e-17
            # rounding there; an error bar cannot be negative.
            low = np.clip(rate - np.array([c["ci95"][0] for c in chain]), 0, None)
            high = np.clip(np.array([c["ci95"][1] for c in chain]) - rate, 0, None)
            ax.errorbar(
                k, rate, yerr=[low, high], marker="o", capsize=3, label=HEADERS.get(name, name)
            )
        ax.set_title(task)
        ax.set_xlabel("sub-task k (all of 1..k succeeded)")
        ax.set_xticks(k)
        ax.set_ylim(-0.05, 1.05)
    axes[0, 0].set_ylabel("success rate")
    axes[0, -1].legend(fontsize=7)
    if payload["reduced"]:
        fig.suptitle("REDUCED planning run (not Table I's protocol)", color="tab:red")
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path
