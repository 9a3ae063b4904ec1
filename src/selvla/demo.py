"""`selvla demo --out demo_out`: the main job, end to end on a CPU in minutes.

Collects expert demonstrations of every task (oracle camera labels come with them, from each
task's per-phase rule), trains a CPU-sized routed policy (the paper's `router_wrist_prompt`),
evaluates it closed-loop on unseen seeds, and writes `OUT/report.md` with the success table, a
router-timeline plot and a video. With `--results PATH` (as `make demo` passes
`results/demo.json`) it also writes its numbers: the average sub-task success over the tasks,
each task's, the stage times, the seconds since `--started-at` (`make demo` passes the time it
started, install included) and the commit. Every stage is resumable: rerunning continues where
an interrupted demo stopped. Thin: the work lives in `selvla.study.pipeline`.
"""

import argparse
import json
import os
import platform
import shutil
import time
from pathlib import Path
from typing import Any

from selvla.core import atomic
from selvla.core.bench import provenance
from selvla.core.errors import InvalidValueError
from selvla.eval.report import summarize, to_markdown
from selvla.eval.rollout import EVAL_SEED_START
from selvla.study.pipeline import Pipeline, PipelineConfig

DEFAULTS = {
    "episodes": 50,
    "steps": 3500,
    "batch_size": 32,
    "trials": 10,
    "preset": "router_wrist_prompt",
}
"""The competence recipe's data and batch (`selvla.study.competence.Recipe`: 50 demonstrations
per task, batch 32) with fewer steps; the presets bring the recipe's levers and evaluation its
temporally ensembled execution. The steps are the 25-minute budget's: the recipe's exported
policies on validation seeds scored 32.5 % at 2,500 and 59.4 % at 5,000 steps of its
10,000-step run (`selvla eval --policy-step`, docs/competence.md), and about 3,500 steps fit
the budget beside collection and ensembled evaluation. Measured from a fresh clone at 91a49d4
alone on the machine: 18 min 30 s in all, 40.6 % average sub-task success on ten test seeds per
task (results/demo.json); every earlier measurement is in docs/demo.md."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="demo_out")
    p.add_argument("--tasks", nargs="+", default=None, help="default: every task")
    p.add_argument("--episodes", type=int, default=DEFAULTS["episodes"], help="demos per task")
    p.add_argument("--steps", type=int, default=DEFAULTS["steps"], help="training steps")
    p.add_argument("--batch-size", type=int, default=DEFAULTS["batch_size"])
    p.add_argument("--trials", type=int, default=DEFAULTS["trials"], help="eval trials per task")
    p.add_argument("--preset", default=DEFAULTS["preset"])
    p.add_argument("--size", default="cpu", help="model size preset")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--max-steps", type=int, help="eval episode cap (default: the task's)")
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="expert processes collecting and envs evaluating (default: the machine's cores)",
    )
    p.add_argument("--results", help="also write the demo's numbers to this JSON file")
    p.add_argument(
        "--started-at", type=float, help="Unix time the whole run started (default: now)"
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    from selvla.sim import TASK_NAMES

    started = time.perf_counter()
    started_at = time.time() if args.started_at is None else args.started_at
    if not 0 < started_at <= time.time():
        raise InvalidValueError(
            f"--started-at {args.started_at}: expected a Unix time in the past (date +%s)"
        )
    out = Path(args.out)
    config = PipelineConfig(
        root=out,
        tasks=tuple(args.tasks or TASK_NAMES),
        episodes_per_task=args.episodes,
        image_size=args.image_size,
        presets=(args.preset,),
        train_overrides={
            "size": args.size,
            "steps": args.steps,
            "batch_size": args.batch_size,
            "warmup_steps": min(200, args.steps // 10),
            "checkpoint_every": 500,
        },
        trials=args.trials,
        num_envs=args.workers,
        collect_workers=args.workers,
        record_trials=1,
        max_steps=args.max_steps,
        progress=not args.no_progress,
    )
    pipeline = Pipeline(config)
    per_task = pipeline.run_all()[args.preset]
    report = write_report(pipeline, args.preset, per_task, time.perf_counter() - started)
    if args.results:
        write_results(Path(args.results), pipeline, per_task, time.time() - started_at)
    print(f"demo finished in {time.perf_counter() - started:.0f} s → {report}")
    return 0


def write_results(path: Path, pipeline: Pipeline, per_task: dict[str, Any], seconds: float) -> None:
    """The demo's numbers (`results/demo.json` under `make demo`): `average` over the tasks,
    each task's average and sub-task rates, `seconds` of the whole run, the stage times, the
    settings and who made it (the command, the commit, the machine)."""
    results = summarize(per_task)
    payload = {
        "average": results["overall"]["average"],
        "tasks": {
            task: {
                "average": summary["average"],
                "subtasks": {name: s["rate"] for name, s in summary["subtasks"].items()},
                "trials": summary["trials"],
            }
            for task, summary in per_task.items()
        },
        "seconds": seconds,
        "stage_seconds": pipeline.times(),
        "config": {
            "episodes_per_task": pipeline.config.episodes_per_task,
            "trials": pipeline.config.trials,
            "train": pipeline.config.train_overrides,
            "preset": pipeline.config.presets[0],
            "workers": pipeline.config.collect_workers,
        },
        "_meta": provenance(),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_json(path, payload)


def write_report(pipeline: Pipeline, preset: str, per_task: dict[str, Any], seconds: float) -> Path:
    """`report.md` beside the pipeline folders, with the plot and video copied next to it."""
    out = pipeline.root
    results = summarize(per_task)
    atomic.write_json(out / "results.json", results)
    lines = [
        "# SelVLA demo report",
        "",
        f"Policy preset `{preset}` trained on {pipeline.collect()['result']['episodes']} "
        f"expert demonstrations ({', '.join(per_task)}), evaluated closed-loop on unseen seeds "
        f"(≥ {EVAL_SEED_START}). Machine: {platform.machine()}, {platform.system()}.",
        "",
        to_markdown(results, title="Sub-task success"),
    ]
    media = []
    for task, summary in per_task.items():
        folder = pipeline.eval_dir(preset, task)
        for name in summary.get("files", []):
            if name.endswith((".png", ".mp4")):
                shutil.copy2(folder / name, out / name)
                media.append(name)
    pngs = [m for m in media if m.endswith(".png")]
    videos = [m for m in media if m.endswith(".mp4")]
    if pngs:
        lines += ["## Router timelines (weights vs oracle labels)", ""]
        lines += [f"![{name}]({name})" for name in pngs] + [""]
    if videos:
        lines += ["## Videos (router weights drawn under the views)", ""]
        lines += [f"- [{name}]({name})" for name in videos] + [""]
    train_record = json.loads((pipeline.run_dir(preset) / "config.json").read_text())
    times = pipeline.times()
    lines += [
        "## Stages",
        "",
        "| stage | seconds |",
        "|---|---|",
        *[f"| {name} | {value:.0f} |" for name, value in times.items()],
        f"| **total (this invocation)** | {seconds:.0f} |",
        "",
        f"Trainable parameters: {train_record['trainable_parameters']:,}. "
        f"Training config: `{json.dumps(train_record['train'])}`",
        "",
    ]
    path = out / "report.md"
    atomic.write_text(path, "\n".join(lines))
    return path
