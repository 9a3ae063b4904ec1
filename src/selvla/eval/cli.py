"""`selvla eval`: parse, call `selvla.eval.evaluator.evaluate_run`, print the table."""

import argparse

from selvla.eval.evaluator import evaluate_run
from selvla.eval.report import to_markdown
from selvla.eval.rollout import EVAL_SEED_START


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla eval", description="Closed-loop evaluation of a run.")
    p.add_argument("--run", required=True, help="run folder written by `selvla train`")
    p.add_argument("--task", default="all", help="a task name or 'all'")
    p.add_argument("--trials", type=int, default=50, help="episodes per task")
    p.add_argument("--num-envs", type=int, default=1, help="parallel envs (subprocesses if > 1)")
    p.add_argument("--execute-steps", type=int, default=8, help="actions run per chunk")
    p.add_argument(
        "--temporal-ensemble",
        type=float,
        metavar="M",
        help="ACT's temporal ensembling with weights exp(-M*i), oldest chunk i=0 (ACT: "
        "--temporal-ensemble 0.01 --execute-steps 1, a query every step); default off",
    )
    p.add_argument("--max-steps", type=int, help="episode cap (default: the task's)")
    p.add_argument("--seed-start", type=int, default=EVAL_SEED_START)
    p.add_argument("--videos", type=int, default=2, help="trials per task recorded as video")
    p.add_argument("--timelines", type=int, default=4, help="trials per task in the timeline")
    p.add_argument("--out", help="output folder (default RUN/eval)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    results = evaluate_run(
        args.run,
        args.task,
        out_dir=args.out,
        progress=not args.no_progress,
        device=args.device,
        trials=args.trials,
        num_envs=args.num_envs,
        execute_steps=args.execute_steps,
        temporal_ensemble=args.temporal_ensemble,
        max_steps=args.max_steps,
        seed_start=args.seed_start,
        record_trials=args.videos,
        timeline_trials=args.timelines,
    )
    print(to_markdown(results, title=f"Evaluation of {args.run}"))
    return 0
