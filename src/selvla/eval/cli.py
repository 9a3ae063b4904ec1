"""`selvla eval`: parse, call `selvla.eval.evaluator.evaluate_run` (or, with `--server`,
`selvla.eval.remote.evaluate_remote`), print the table."""

import argparse
import math
import os
from typing import Any

from selvla.core.errors import InvalidValueError
from selvla.eval.evaluator import evaluate_run
from selvla.eval.faults import FAULT_KINDS
from selvla.eval.protocol import API_KEY_ENV
from selvla.eval.report import to_markdown
from selvla.eval.rollout import EVAL_SEED_START, EXECUTE_STEPS, TEMPORAL_ENSEMBLE


def add_execution_arguments(p: argparse.ArgumentParser) -> None:
    """`--temporal-ensemble M|off` and `--execute-steps N`: how predicted chunks are executed
    (`selvla.eval.rollout.chunk_executor`), for every command that rolls a policy out."""
    p.add_argument(
        "--temporal-ensemble",
        type=_coefficient,
        default=TEMPORAL_ENSEMBLE,
        metavar="M|off",
        help="ACT's temporal ensembling with weights exp(-M*i), oldest chunk i=0; 'off' "
        f"executes chunks receding-horizon (default {TEMPORAL_ENSEMBLE}, ACT's)",
    )
    p.add_argument(
        "--execute-steps",
        type=int,
        default=EXECUTE_STEPS,
        help="steps between policy queries (with --temporal-ensemble off: actions run per "
        f"chunk, e.g. 8 of 16); default {EXECUTE_STEPS}",
    )


def _coefficient(text: str) -> float | None:
    if text == "off":
        return None
    try:
        m = float(text)
    except ValueError:
        m = math.nan
    if not math.isfinite(m):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a finite coefficient m (ACT uses 0.01) or 'off'"
        )
    return m


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla eval", description="Closed-loop evaluation of a run.")
    p.add_argument(
        "--run", help="run folder written by `selvla train` (required unless --server is given)"
    )
    p.add_argument("--task", default="all", help="a task name or 'all'")
    p.add_argument("--trials", type=int, default=50, help="episodes per task")
    p.add_argument("--num-envs", type=int, default=1, help="parallel envs (subprocesses if > 1)")
    add_execution_arguments(p)
    p.add_argument(
        "--noise-temperature",
        type=float,
        metavar="T",
        help="scale of the sampler's starting noise in [0, 1] (0: deterministic chunks, 1: "
        "pi0's); default: the policy's own (0.5 for the presets)",
    )
    p.add_argument("--max-steps", type=int, help="episode cap (default: the task's)")
    p.add_argument("--seed-start", type=int, default=EVAL_SEED_START)
    p.add_argument("--videos", type=int, default=2, help="trials per task recorded as video")
    p.add_argument("--timelines", type=int, default=4, help="trials per task in the timeline")
    p.add_argument(
        "--policy-step",
        type=int,
        help="evaluate the policy the run exported at this step (`export_every`; default: "
        "the final policy), into RUN/eval/step_NNNNNN unless --out says otherwise",
    )
    p.add_argument("--out", help="output folder (default RUN/eval)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--server",
        metavar="ws://HOST:PORT",
        help="evaluate the policy a `selvla serve` server serves (with --run: that run's "
        "training seeds are refused; without it --out is required)",
    )
    p.add_argument(
        "--api-key",
        default=os.environ.get(API_KEY_ENV),
        help=f"the server's API key (default: ${API_KEY_ENV})",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="VIEW:KIND[@SECONDS]",
        help=f"inject a sensor fault, kinds {', '.join(FAULT_KINDS)}; from SECONDS into each "
        "episode, or a random time without it (repeatable)",
    )
    p.add_argument(
        "--watchdog",
        action="store_true",
        help="mask black, saturated and frozen views as missing before the policy sees them",
    )
    p.add_argument(
        "--frozen-after",
        action="append",
        default=[],
        metavar="VIEW=N",
        help="with --watchdog, VIEW is frozen once a frame repeats N times in a row, not "
        "once (a sensor slower than the control rate repeats frames; repeatable)",
    )
    p.add_argument(
        "--gripper-newest",
        action="store_true",
        help="with temporal ensembling, execute the gripper command from the newest chunk "
        "(the joints stay ensembled)",
    )
    p.add_argument(
        "--close-hold",
        type=int,
        default=0,
        metavar="STEPS",
        help="a blocking close: when the gripper command turns to closed, the arm holds that "
        "step's joint targets for STEPS control steps (0 = off)",
    )
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if args.server is not None:
        return _main_remote(args)
    if args.run is None:
        raise InvalidValueError("--run is required (or --server to evaluate a served policy)")
    results = evaluate_run(
        args.run,
        args.task,
        out_dir=args.out or _step_out(args.run, args.policy_step),
        policy_step=args.policy_step,
        progress=not args.no_progress,
        device=args.device,
        noise_temperature=args.noise_temperature,
        **_rollout(args),
    )
    print(to_markdown(results, title=f"Evaluation of {args.run}"))
    return 0


def _step_out(run: str, policy_step: int | None) -> str | None:
    """An exported policy's default output folder, beside the final policy's (RUN/eval)."""
    return None if policy_step is None else f"{run}/eval/step_{policy_step:06d}"


def _main_remote(args: argparse.Namespace) -> int:
    from selvla.eval.remote import evaluate_remote

    if args.noise_temperature is not None or args.policy_step is not None:
        raise InvalidValueError(
            "--noise-temperature and --policy-step choose a local policy; with --server the "
            "served policy is evaluated as it is served"
        )
    if args.out is None and args.run is None:
        raise InvalidValueError("--server needs --out (or --run, whose eval folder is used)")
    out = args.out or f"{args.run}/eval_remote"
    results = evaluate_remote(
        args.server,
        args.task,
        out_dir=out,
        api_key=args.api_key or None,
        run_dir=args.run,
        progress=not args.no_progress,
        **_rollout(args),
    )
    print(to_markdown(results, title=f"Evaluation of {args.server}"))
    return 0


def _rollout(args: argparse.Namespace) -> dict[str, Any]:
    """The `RolloutConfig` fields the options set."""
    return dict(
        trials=args.trials,
        num_envs=args.num_envs,
        execute_steps=args.execute_steps,
        temporal_ensemble=args.temporal_ensemble,
        max_steps=args.max_steps,
        seed_start=args.seed_start,
        record_trials=args.videos,
        timeline_trials=args.timelines,
        faults=tuple(args.fault),
        watchdog=args.watchdog,
        frozen_after=tuple(args.frozen_after),
        gripper_newest=args.gripper_newest,
        close_hold=args.close_hold,
    )
