"""`selvla sim render|tasks`: render an expert episode to MP4, or list the tasks."""

import argparse

from selvla.core import strict_json
from selvla.core.constants import VIEWS
from selvla.sim import TASK_NAMES, get_task_spec, run_expert
from selvla.sim.env import check_image_size, check_views
from selvla.sim.video import episode_frames, write_video


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla sim", description=__doc__)
    verbs = parser.add_subparsers(dest="verb", required=True)
    render = verbs.add_parser("render", help="write a video of an expert episode")
    render.add_argument("--task", required=True, help=f"one of: {', '.join(TASK_NAMES)}")
    render.add_argument("--seed", type=int, default=0)
    render.add_argument("--out", required=True, help="output .mp4 file")
    render.add_argument("--size", type=int, default=96, help="image size of every view")
    render.add_argument("--scale", type=int, default=2, help="integer upscaling in the video")
    render.add_argument("--views", nargs="+", default=list(VIEWS), help="views to show")
    tasks = verbs.add_parser("tasks", help="print every task's spec as JSON")
    tasks.add_argument("--task", default=None)
    args = parser.parse_args(argv)

    if args.verb == "tasks":
        names = [args.task] if args.task else TASK_NAMES
        specs = {}
        for name in names:
            spec = get_task_spec(name)
            specs[name] = {
                "prompt": spec.prompt,
                "phases": list(spec.phases),
                "oracle": {phase: list(views) for phase, views in spec.oracle},
                "subtasks": list(spec.subtasks),
                # An event is latched when it happens, an outcome read at the episode's end.
                "subtask_kinds": {name: spec.subtask_kind(name) for name in spec.subtasks},
                "max_steps": spec.max_steps,
            }
        print(strict_json.dumps(specs, indent=2))
        return 0

    get_task_spec(args.task)  # an unknown task fails before any work
    views = check_views(args.views)
    episode = run_expert(args.task, args.seed, image_size=check_image_size(args.size), views=views)
    path = write_video(args.out, episode_frames(episode, scale=max(1, args.scale)))
    outcome = ", ".join(
        f"{name}={'ok' if ok else 'FAILED'}" for name, ok in episode.success.items()
    )
    print(f"wrote {path} ({len(episode)} frames at 15 fps); {outcome}")
    return 0
