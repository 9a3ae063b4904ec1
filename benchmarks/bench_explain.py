"""`selvla bench explain`: does the router read the right things, phase by phase?

For each routed run and task, closed-loop episodes on validation seeds (300000..) are explained
(`selvla.eval.explain`): every `--every`-th observation gets the saliency of the router's weights
over the wrist view (occlusion sensitivity by default; the sum over routed views, i.e. the L1
change of the weight vector) and the simulator's segmentation of that view. Per phase, the share
of saliency mass on each task-relevant region (the objects, the valve handle, the button, the
gripper–object contact region, and all of them: `relevant`) is set against the share of the
image those pixels cover (lift = mass / area; 1 = no preference). The deletion check says
whether the maps are faithful: hiding the window of most mass vs random windows of the same
size. As a reference, an untrained router of the same preset is explained on the same frames
(`--no-control` skips it): what any router's maps show on these images. Writes
results/router_attention.{json,png}; a run folder that does not exist is listed under
"missing" with the command that would make it.
"""

import argparse
from pathlib import Path
from typing import Any

import torch

from selvla.core.bench import format_table, project_root, write_results
from selvla.core.errors import InvalidValueError
from selvla.eval.attention import RELEVANT, PhaseOverlap
from selvla.eval.explain import (
    ExplainConfig,
    ExplainedEpisode,
    explain_episode,
    faithfulness,
    load_routed_run,
)
from selvla.eval.explain_figure import plot_scene_overlap
from selvla.eval.rollout import VALIDATION_SEED_START
from selvla.model import Policy
from selvla.model.saliency import METHODS
from selvla.sim import TASK_NAMES, get_task_spec

RUNS = {
    "router_wrist_prompt (oracle labels)": "runs/competence/arms/recipe/runs/router_wrist_prompt",
    "router_wrist_prompt_no_labels": (
        "runs/competence/arms/recipe/runs/router_wrist_prompt_no_labels"
    ),
}
"""Default runs: the competence recipe (oracle labels, λ = 0.1) and the same preset and recipe
with λ = 0 (no routing labels), both as `selvla bench competence` leaves them."""

MAKE = {
    "router_wrist_prompt (oracle labels)": "selvla bench competence --arms recipe --no-curves",
    "router_wrist_prompt_no_labels": "selvla bench competence --preset "
    "router_wrist_prompt_no_labels --arms recipe --no-curves",
}
"""How to make a default run that is missing: the recipe's arm, on the same data."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench explain", description=__doc__)
    p.add_argument(
        "--runs",
        nargs="+",
        metavar="LABEL=PATH[@STEP]",
        help="routed run folders (@STEP: the policy exported at that step, e.g. mid-training)",
    )
    p.add_argument("--tasks", nargs="+", default=list(TASK_NAMES))
    p.add_argument("--episodes", type=int, default=2, help="episodes per run and task")
    p.add_argument("--seed-start", type=int, default=VALIDATION_SEED_START)
    p.add_argument("--every", type=int, default=2, help="explain every N-th control step")
    p.add_argument("--method", default="occlusion", choices=METHODS)
    p.add_argument("--max-steps", type=int, help="episode cap (default: the task's)")
    p.add_argument("--out", default="router_attention", help="results/<out>.{json,png}")
    p.add_argument(
        "--no-control",
        dest="control",
        action="store_false",
        help="skip the untrained router explained on the same frames (the reference)",
    )
    return p


def run_table(args: argparse.Namespace) -> dict[str, str]:
    if not args.runs:
        return dict(RUNS)
    pairs = [item.split("=", 1) if "=" in item else [Path(item).name, item] for item in args.runs]
    return {label: path for label, path in pairs}


def describe(record: dict[str, Any], path: str) -> dict[str, Any]:
    train, data = record.get("train", {}), record.get("data", {})
    return {
        "path": path,
        "preset": record.get("policy_config", {}).get("name"),
        "labels": train.get("labels"),
        "routing_loss_weight": record.get("routing_loss_weight"),
        "steps_planned": train.get("steps"),
        "batch_size": train.get("batch_size"),
        "size": train.get("size"),
        "data": data.get("path"),
        "episodes": data.get("episodes"),
        # A training checkpoint exported while its run still trained (not a finished run).
        "exported_from_checkpoint": record.get("exported_from_checkpoint"),
    }


def untrained_control(policy: Policy) -> Policy:
    """The same preset and normaliser with freshly initialised weights (seed 0)."""
    torch.manual_seed(0)
    return Policy(policy.config, policy.normalizer).eval()


def policy_step(record: dict[str, Any], step: int | None) -> int | None:
    """The training step of the explained weights."""
    if step is not None:
        return step
    exported = record.get("exported_from_checkpoint")
    return exported["step"] if exported else record.get("train", {}).get("steps")


def explain_task(
    policy: Policy, task: str, args: argparse.Namespace, config: ExplainConfig
) -> dict[str, Any]:
    seeds = range(args.seed_start, args.seed_start + args.episodes)
    control = untrained_control(policy) if args.control else None
    episodes: list[ExplainedEpisode] = []
    overlap, reference = PhaseOverlap(), PhaseOverlap()
    for seed in seeds:
        episode, groups = explain_episode(
            policy, task, seed, config, control=control, progress=False
        )
        episodes.append(episode)
        overlap.extend(episode.overlap(groups))
        if control is not None:
            reference.extend(episode.overlap(groups, control=True))
        print(f"  {task} seed {seed}: {episode.length} steps, success {episode.subtask_success}")
    phases = tuple(dict.fromkeys(get_task_spec(task).phases))
    return {
        "seeds": list(seeds),
        "steps": [e.length for e in episodes],
        "subtask_success": [e.subtask_success for e in episodes],
        "scene_overlap": overlap.summary(phases),
        "scene_overlap_untrained_control": reference.summary(phases) if control else None,
        "faithfulness": faithfulness(episodes),
        "_episodes": episodes,
    }


def explain_runs(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, str]]:
    root = project_root()
    config = ExplainConfig(method=args.method, every=args.every, max_steps=args.max_steps)
    runs: dict[str, Any] = {}
    missing: dict[str, str] = {}
    for label, path in run_table(args).items():
        path, _, at = path.partition("@")
        step = int(at) if at else None
        folder = Path(path) if Path(path).is_absolute() else root / path
        exported = folder / ("policy" if step is None else f"policy_steps/step_{step:06d}")
        if not exported.exists():
            missing[label] = MAKE.get(label, f"(no exported policy {exported})")
            print(f"{label}: missing ({exported})")
            continue
        seeds = list(range(args.seed_start, args.seed_start + args.episodes))
        policy, record = load_routed_run(folder, seeds, step)
        print(f"{label}: {exported}")
        tasks = {task: explain_task(policy, task, args, config) for task in args.tasks}
        every = [e for t in tasks.values() for e in t.pop("_episodes")]
        runs[label] = {
            **describe(record, path),
            "policy_step": policy_step(record, step),
            "tasks": tasks,
            "faithfulness": faithfulness(every),
        }
    return runs, missing


def table_rows(runs: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for label, run in runs.items():
        for task, result in run["tasks"].items():
            for phase, regions in result["scene_overlap"].items():
                cell = regions.get(RELEVANT)
                control = (result["scene_overlap_untrained_control"] or {}).get(phase, {})
                if cell:
                    rows.append([label, task, phase, cell["frames"], cell["mass"], cell["area"],
                                 cell["lift"], control.get(RELEVANT, {}).get("lift")])  # fmt: skip
    return rows


def with_controls(runs: dict[str, Any]) -> dict[str, Any]:
    """The runs, each followed by its untrained control (same frames), for the figure."""
    out = {}
    for label, run in runs.items():
        out[label] = run
        tasks = {
            task: {"scene_overlap": result["scene_overlap_untrained_control"]}
            for task, result in run["tasks"].items()
            if result.get("scene_overlap_untrained_control")
        }
        if tasks:
            out[f"untrained router, {label}'s frames"] = {"tasks": tasks}
    return out


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    for task in args.tasks:
        if task not in TASK_NAMES:
            raise InvalidValueError(f"unknown task {task!r}; valid: {list(TASK_NAMES)}")
    runs, missing = explain_runs(args)
    if not runs:  # keep the results file of an earlier run rather than overwrite it with nothing
        raise SystemExit(
            f"selvla bench explain: no run to explain, results/{args.out}.json not written; "
            + "; ".join(f"{label}: make it with {how}" for label, how in missing.items())
        )
    header = ["run", "task", "phase", "frames", "mass on relevant", "area", "lift", "control lift"]
    print(format_table(header, table_rows(runs)))
    for label, run in runs.items():
        print(f"{label}: faithfulness {run['faithfulness']}")
    payload = {
        "method": args.method,
        "map": "sum over routed views of each view's weight saliency over the wrist view",
        "every": args.every,
        "episodes_per_task": args.episodes,
        "seed_start": args.seed_start,
        "runs": runs,
        "missing": missing,
    }
    path = write_results(args.out, payload)
    if runs:
        plot_scene_overlap(
            with_controls(runs), path.with_suffix(".png"), title=f"router saliency ({args.method})"
        )
    print(f"wrote {path}")
    return 0
