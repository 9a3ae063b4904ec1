"""`selvla explain`: parse, call `selvla.eval.explain.explain_run`, print where the files are."""

import argparse

from selvla.eval.cli import add_execution_arguments
from selvla.eval.explain import ExplainConfig, explain_run
from selvla.model.saliency import METHODS


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="selvla explain",
        description="Where a run's router looks on the wrist view, over one closed-loop episode: "
        "a nine-key-frame figure (wrist image, router saliency, router weights) and a video.",
    )
    p.add_argument("--run", required=True, help="run folder written by `selvla train`")
    p.add_argument("--task", required=True, help="a task name")
    p.add_argument("--seed", type=int, required=True, help="layout seed (not a training seed)")
    p.add_argument("--method", default="occlusion", choices=METHODS, help="saliency method")
    p.add_argument("--patch", type=int, default=8, help="occlusion square side, pixels")
    p.add_argument("--stride", type=int, default=4, help="occlusion step, pixels")
    p.add_argument("--ig-steps", type=int, default=32, help="integrated-gradients steps")
    p.add_argument("--every", type=int, default=1, help="explain every N-th control step")
    add_execution_arguments(p)
    p.add_argument("--max-steps", type=int, help="episode cap (default: the task's)")
    p.add_argument(
        "--policy-step", type=int, help="the policy exported at this step (default: the final)"
    )
    p.add_argument("--out", help="output folder (default RUN/explain)")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    config = ExplainConfig(
        method=args.method,
        patch=args.patch,
        stride=args.stride,
        ig_steps=args.ig_steps,
        every=args.every,
        execute_steps=args.execute_steps,
        temporal_ensemble=args.temporal_ensemble,
        max_steps=args.max_steps,
    )
    summary = explain_run(
        args.run,
        args.task,
        args.seed,
        config,
        out_dir=args.out,
        policy_step=args.policy_step,
        progress=not args.no_progress,
    )
    check = summary["faithfulness"]
    print(f"{summary['task']} seed {summary['seed']}: {summary['steps']} steps")
    print(
        f"faithfulness: hiding the top window changes the weights by "
        f"{check['top_window_change']}, a random one by {check['random_window_change']} "
        f"(top beats random on {check['top_beats_random']} of {check['frames']} frames)"
    )
    for name, path in summary["files"].items():
        print(f"{name}: {path}")
    return 0
