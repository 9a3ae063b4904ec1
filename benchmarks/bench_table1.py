"""`selvla bench table1`: the paper's Table I and long-horizon figure, in simulation.

Collects demonstrations of every task, trains every Table I preset (and, with
`--labeling-study`, the paper's router without labels and on noisy labels), evaluates each on
unseen seeds, and writes `results/table1.json`, `results/table1.md` and
`results/long_horizon.png`. One resumable command: every stage leaves a marker under
`--root`, so rerunning it continues where it stopped. `--reduced` runs a small version for
planning (clearly labelled as such in every output); its per-stage times are in the results.
"""

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from selvla.core import atomic
from selvla.core.bench import format_table, project_root, write_results
from selvla.eval.offline import HELDOUT_SEED_START
from selvla.eval.paired import paired_difference
from selvla.eval.pipeline import HELDOUT_EPISODES, Pipeline, PipelineConfig
from selvla.eval.report import format_rate, summarize
from selvla.eval.rollout import EVAL_SEED_START
from selvla.train.config import TABLE1_POLICIES, train_config

FULL = {"episodes": 50, "trials": 50, "steps": 10000}
"""Budget (measured on this 2-core machine when idle): collection ~2.5 s per episode (6 min),
a `cpu`-size training step at batch 32 ~0.1-0.15 s (10000 steps: 17-25 min per preset), a
300-step evaluation trial ~3 s (750 trials: ~40 min): about 2.5 h in all, inside 4 h. The demo
needed ~64k training samples on 24 demonstrations before sub-tasks succeeded; 10000 x 32 is
~320k samples on 150."""
REDUCED = {"episodes": 8, "trials": 5, "steps": 300}
BASELINE = "static_multimodal"
"""The preset every other is compared with, trial by trial: the paper's static fusion."""
LABELING_STUDY = ("router_wrist_prompt_no_labels", "router_wrist_prompt_noisy_labels")
HEADERS = {
    "rgb_only": "w/o Multimodal",
    "static_multimodal": "w/ Multimodal",
    "router_wrist_state": "Router: Wrist + State",
    "router_external_prompt": "Router: Ext. + Prompt",
    "router_wrist_prompt": "Router: Wrist + Prompt",
    "router_wrist_prompt_no_labels": "Wrist + Prompt, no labels",
    "router_wrist_prompt_noisy_labels": "Wrist + Prompt, noisy labels",
}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench table1", description=__doc__.split("\n\n")[0])
    p.add_argument("--root", default="runs/table1", help="work folder (data, runs, markers)")
    p.add_argument("--reduced", action="store_true", help=f"small planning run: {REDUCED}")
    p.add_argument("--episodes", type=int, help=f"demos per task (full: {FULL['episodes']})")
    p.add_argument("--trials", type=int, help=f"eval trials per task (full: {FULL['trials']})")
    p.add_argument("--steps", type=int, help=f"training steps per preset (full: {FULL['steps']})")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--size", default="cpu")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--presets", nargs="+", default=list(TABLE1_POLICIES))
    p.add_argument("--tasks", nargs="+", default=None, help="default: every task")
    p.add_argument("--labeling-study", action="store_true", help=f"also {LABELING_STUDY}")
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    from selvla.sim import TASK_NAMES

    scale = REDUCED if args.reduced else FULL
    episodes = args.episodes or scale["episodes"]
    trials = args.trials or scale["trials"]
    steps = args.steps or scale["steps"]
    presets = tuple(args.presets) + (LABELING_STUDY if args.labeling_study else ())
    tasks = tuple(args.tasks or TASK_NAMES)
    # Anything below the protocol, or another model or image size, is a planning run.
    defaults = parser().parse_args([])
    reduced = (
        episodes < FULL["episodes"]
        or trials < FULL["trials"]
        or steps < FULL["steps"]
        or set(tasks) != set(TASK_NAMES)
        or any(
            getattr(args, k) != getattr(defaults, k) for k in ("size", "batch_size", "image_size")
        )
    )
    config = PipelineConfig(
        root=Path(args.root),
        tasks=tasks,
        episodes_per_task=episodes,
        image_size=args.image_size,
        presets=presets,
        train_overrides={
            "size": args.size,
            "steps": steps,
            "batch_size": args.batch_size,
            "warmup_steps": min(200, steps // 10),
            "checkpoint_every": max(1, min(500, steps // 4)),
        },
        trials=trials,
        num_envs=args.num_envs,
        record_trials=1,
        progress=not args.no_progress,
    )
    pipeline = Pipeline(config)
    started = time.perf_counter()
    pipeline.claim()
    pipeline.collect()
    pipeline.collect_heldout()
    if any(train_config(p).label_source == "noisy" for p in presets):
        pipeline.perturb_labels()
    table: dict[str, dict[str, Any]] = {}
    offline: dict[str, dict[str, Any]] = {}
    for preset in presets:
        pipeline.train(preset)
        table[preset] = {t: pipeline.evaluate(preset, t)["result"] for t in tasks}
        offline[preset] = pipeline.offline(preset)["result"]
        write_outputs(table, offline, pipeline, reduced, complete=False, args=args)
    complete = set(TABLE1_POLICIES) <= set(table)
    write_outputs(table, offline, pipeline, reduced, complete=complete, args=args)
    print(f"table1 finished in {time.perf_counter() - started:.0f} s (this invocation)")
    return 0


def preset_summary(per_task: dict[str, Any]) -> dict[str, Any]:
    """{"tasks", "average", "std_over_tasks"}: the evaluator's summary, flattened."""
    summary = summarize(per_task)
    return {"tasks": summary["tasks"], **summary["overall"]}


def paired_vs_static(
    pipeline: Pipeline, presets: list[str], tasks: tuple[str, ...]
) -> dict[str, dict[str, Any]]:
    """Each preset's average sub-task success minus static fusion's, paired trial by trial
    (every preset is evaluated on the same seeds), with a bootstrap 95% interval."""
    if BASELINE not in presets:
        return {}

    def per_trial(preset: str) -> dict[str, float]:
        scores = {}
        for task in tasks:
            results = json.loads((pipeline.eval_dir(preset, task) / "results.json").read_text())
            for episode in results["tasks"][task]["episodes"]:
                done = list(episode["subtask_success"].values())
                scores[f"{task}/{episode['seed']}"] = sum(done) / len(done)
        return scores

    baseline = per_trial(BASELINE)
    return {p: paired_difference(per_trial(p), baseline) for p in presets if p != BASELINE}


def write_outputs(
    table: dict[str, dict[str, Any]],
    offline: dict[str, dict[str, Any]],
    pipeline: Pipeline,
    reduced: bool,
    complete: bool,
    args: argparse.Namespace,
) -> None:
    config = pipeline.config
    payload = {
        "reduced": reduced,
        "complete": complete,
        "note": (
            "REDUCED planning run: fewer demonstrations, trials and training steps than the "
            "paper's protocol; not a reproduction of Table I."
            if reduced
            else "Full protocol: 50 demonstrations per task, >= 50 trials per task."
        ),
        "protocol": {
            "episodes_per_task": config.episodes_per_task,
            "trials_per_task": config.trials,
            "train": config.train_overrides,
            "image_size": config.image_size,
            "execute_steps": config.execute_steps,
            "training_seeds": "0.. per task (collection, failed expert seeds skipped)",
            "eval_seeds": f"{EVAL_SEED_START}..{EVAL_SEED_START + config.trials - 1} per task",
            "heldout_seeds": f"{HELDOUT_SEED_START}.. per task, {HELDOUT_EPISODES} demonstrations",
        },
        "presets": {p: preset_summary(t) for p, t in table.items()},
        "offline": offline,
        "paired_vs_static": paired_vs_static(pipeline, list(table), config.tasks),
        "stage_seconds": pipeline.times(),
        "wall_clock_seconds": pipeline.wall_clock()["seconds"],
    }
    write_results("table1", payload)
    results = project_root() / "results"
    atomic.write_text(results / "table1.md", to_markdown(payload))
    plot_long_horizon(payload, results / "long_horizon.png")
    rows = [
        [HEADERS.get(p, p), *[f"{100 * s['tasks'][t]['average']:.0f}%" for t in s["tasks"]],
         f"{100 * s['average']:.1f}%"]
        for p, s in payload["presets"].items()
    ]  # fmt: skip
    tasks = list(next(iter(table.values())))
    print(format_table(["preset", *tasks, "average"], rows), file=sys.stderr)


def _cell(rate: dict[str, Any]) -> str:
    return format_rate(rate, sep="<br>")


def to_markdown(payload: dict[str, Any]) -> str:
    presets = payload["presets"]
    names = list(presets)
    tasks = list(next(iter(presets.values()))["tasks"])
    lines = ["# Table I in simulation: sub-task success per policy input", ""]
    if payload["reduced"]:
        lines += [f"> **{payload['note']}**", ""]
    if not payload["complete"]:
        lines += ["> Partial: the study is still running; presets missing below are pending.", ""]
    proto = payload["protocol"]
    lines += [
        f"{proto['episodes_per_task']} demonstrations per task, {proto['trials_per_task']} "
        f"closed-loop trials per task on unseen seeds ({proto['eval_seeds']}), "
        f"{proto['train']['steps']} training steps per preset at batch "
        f"{proto['train']['batch_size']}, {proto['image_size']} px images. Cells: success "
        "rate (k/n) and Wilson 95% interval.",
        "",
        "| task | sub-task | " + " | ".join(HEADERS.get(n, n) for n in names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for task in tasks:
        subtasks = list(presets[names[0]]["tasks"][task]["subtasks"])
        for sub in subtasks:
            cells = [_cell(presets[n]["tasks"][task]["subtasks"][sub]) for n in names]
            lines.append(f"| {task} | {sub} | " + " | ".join(cells) + " |")
        cells = [f"**{100 * presets[n]['tasks'][task]['average']:.1f}%**" for n in names]
        lines.append(f"| {task} | average | " + " | ".join(cells) + " |")
    cells = [
        f"**{100 * presets[n]['average']:.1f} ± {100 * presets[n]['std_over_tasks']:.1f}%**"
        for n in names
    ]
    lines.append("| **Average SR** | | " + " | ".join(cells) + " |")
    paired = payload.get("paired_vs_static") or {}
    if paired:

        def points(d: dict[str, Any] | None) -> str:
            if d is None:
                return "—"
            low, high = (100 * x for x in d["ci95"])
            return f"{100 * d['mean']:+.1f} [{low:+.1f}, {high:+.1f}]"

        cells = [points(paired.get(n)) for n in names]
        lines.append(f"| **Δ vs {HEADERS[BASELINE]}, paired** | | " + " | ".join(cells) + " |")
        lines += [
            "",
            f"Δ: average sub-task success minus {HEADERS[BASELINE]}'s, in points, paired by "
            "evaluation seed (every preset meets the same layouts), with a bootstrap 95% "
            "interval over the trials.",
        ]
    routed = [n for n in names if any(presets[n]["tasks"][t].get("router") for t in tasks)]
    if routed:
        offline = payload.get("offline") or {}
        lines += [
            "",
            "Router agreement with the oracle labels: share of steps whose top-weighted view is "
            "one the oracle marks active. Closed loop, the oracle follows the env's phase "
            "estimate (the expert's stage machine, which moves on by timeout when a policy "
            "stalls); on the held-out demonstrations it follows the true phase.",
            "",
            "| preset | " + " | ".join(f"{t} (closed loop / held-out)" for t in tasks) + " |",
            "|---|" + "---|" * len(tasks),
        ]

        def top1(router: dict[str, Any] | None) -> str:
            return "—" if not router else f"{router['top1_in_oracle']:.2f}"

        for n in routed:
            held = offline.get(n, {}).get("tasks", {})
            cells = [
                f"{top1(presets[n]['tasks'][t].get('router'))} / "
                f"{top1(held.get(t, {}).get('router'))}"
                for t in tasks
            ]
            lines.append(f"| {HEADERS.get(n, n)} | " + " | ".join(cells) + " |")
    if payload.get("offline"):
        lines += offline_markdown(payload["offline"], payload["protocol"])
    times = payload["stage_seconds"]
    lines += ["", "Measured stage times (s):", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.0f} |" for k, v in times.items()]
    wall = payload.get("wall_clock_seconds")
    lines += ["", f"Sum of stage times: {sum(times.values()) / 3600:.2f} h."]
    if wall is not None:
        lines += [
            f"Wall clock, first stage start to last stage end: {wall / 3600:.2f} h (invocations "
            "sharing the root may run stages side by side on the machine's cores)."
        ]
    lines.append("")
    return "\n".join(lines)


def offline_markdown(offline: dict[str, Any], protocol: dict[str, Any]) -> list[str]:
    """The open-loop probe: mean chunk error per task and phase (lower is better), beside the
    share of the phase's frames where the oracle marks thermal / tactile active."""
    names = list(offline)
    lines = [
        "",
        "Open-loop action error on held-out demonstrations "
        f"({protocol.get('heldout_seeds', 'unseen seeds')}): RMS error of the sampled 16-step "
        "chunk against the expert's, in normalised action units (lower is better; same noise "
        "for every policy). `thermal` / `tactile`: share of the phase's frames where the "
        "oracle marks that view active.",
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
            errors = [offline[n]["tasks"][task]["phases"][phase]["error"] for n in names]
            best = min(errors)
            cells = [f"**{e:.3f}**" if e == best else f"{e:.3f}" for e in errors]
            lines.append(
                f"| {task} | {phase} ({stats['frames']}) | {share['thermal']:.2f} | "
                f"{share['tactile']:.2f} | " + " | ".join(cells) + " |"
            )
    cells = [f"**{offline[n]['error']:.3f}**" for n in names]
    lines.append("| **all** | | | | " + " | ".join(cells) + " |")
    return lines


def plot_long_horizon(payload: dict[str, Any], path: Path) -> Path:
    """Success of sub-tasks 1..k (all of them) against k, one panel per task, one line per
    preset, with Wilson intervals: the paper's long-horizon figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
