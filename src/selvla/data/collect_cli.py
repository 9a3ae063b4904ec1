"""`selvla collect`: record scripted-expert demonstrations as a LeRobotDataset v3.0."""

import argparse

from selvla.core.constants import VIEWS
from selvla.core.errors import check_name
from selvla.data.collect import DART_NOISE, DART_TASKS, CollectPlan, collect, noise_among
from selvla.data.layout import CODECS
from selvla.data.sim_expert import SimExpert
from selvla.data.writer import WriterConfig


def _parser(task_names: tuple[str, ...]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selvla collect", description=__doc__)
    parser.add_argument("--task", required=True, help=f"one of {', '.join(task_names)} or all")
    parser.add_argument("--episodes", type=int, default=50, help="successful episodes per task")
    parser.add_argument("--out", required=True, help="dataset folder")
    parser.add_argument("--image-size", type=int, default=64, help="square image side in pixels")
    parser.add_argument("--views", nargs="+", default=list(VIEWS), help="camera views to record")
    parser.add_argument(
        "--codec",
        default="h264-lossless",
        help=f"one of {', '.join(CODECS)} (default: lossless, the frames evaluation renders)",
    )
    parser.add_argument("--seed", type=int, default=0, help="first expert seed of every task")
    parser.add_argument(
        "--action-noise",
        type=float,
        default=None,
        help="DART: sigma (normalised action units) of noise on the executed joint targets; "
        f"the recorded actions stay the expert's clean ones (default: {DART_NOISE}, 0 with "
        "--early-close; 0 = clean demonstrations)",
    )
    parser.add_argument(
        "--noise-tasks",
        nargs="+",
        default=list(DART_TASKS),
        help="the tasks whose demonstrations get --action-noise, the others collected clean, "
        f"or all (default: {' '.join(DART_TASKS)})",
    )
    parser.add_argument(
        "--early-close",
        type=float,
        default=0.0,
        help="recovery demonstrations: chance (0-1) that the first grasp of an object is "
        "preceded by the gripper closing too early above it, the recovering expert labelling "
        "the way out (0 = none; not with --action-noise)",
    )
    parser.add_argument(
        "--grasp-settle",
        type=int,
        default=0,
        help="control steps (15 Hz) the expert stands still at each grasp pose, the gripper "
        "open, before it closes (0 = closes on arrival)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="expert processes (one core each); the dataset is the same for any number",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str]) -> int:
    from selvla.sim import TASK_NAMES

    args = _parser(TASK_NAMES).parse_args(argv)

    tasks = TASK_NAMES if args.task == "all" else (check_name("task", args.task, TASK_NAMES),)
    views = tuple(check_name("view", v, VIEWS) for v in args.views)
    noise_tasks = None
    if args.noise_tasks != ["all"]:
        noise_tasks = tuple(check_name("noise task", t, TASK_NAMES) for t in args.noise_tasks)
    noise = args.action_noise
    if noise is None:
        noise = 0.0 if args.early_close else DART_NOISE
    action_noise, noise_tasks = noise_among(tuple(tasks), noise, noise_tasks)
    plan = CollectPlan(
        tasks=tuple(tasks),
        episodes_per_task=args.episodes,
        first_seed=args.seed,
        action_noise=action_noise,
        noise_tasks=noise_tasks,
        early_close=args.early_close,
        grasp_settle=args.grasp_settle,
    )
    config = WriterConfig(
        views=views, image_size=(args.image_size, args.image_size), codec=args.codec
    )
    expert = SimExpert()
    try:
        report = collect(
            args.out,
            plan,
            expert,
            config,
            overwrite=args.overwrite,
            progress=not args.no_progress,
            workers=args.workers,
        )
    finally:
        expert.close()
    if report.already_complete:
        print(f"{report.root}: already complete ({report.episodes} episodes); nothing to do")
        return 0
    failed = sum(len(s) for s in report.failed_seeds.values())
    resumed = f", resumed after {report.resumed_from}" if report.resumed_from else ""
    dart = ""
    if plan.action_noise:
        dart = f"; DART σ {plan.action_noise:g} on {', '.join(plan.noise_tasks or plan.tasks)}"
    print(
        f"{report.root}: {report.episodes} episodes, {report.frames} frames{resumed}; "
        f"{failed} failed expert seeds skipped{dart}; {report.seconds:.1f} s"
    )
    return 0
