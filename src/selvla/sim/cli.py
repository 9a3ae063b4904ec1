"""`selvla sim render|tasks|decisions|world-phase`: render an expert episode to MP4, list the
tasks, measure the decision map (`results/decision_map.{json,png}`), or measure how often the
world-state phase agrees with the expert's (`results/world_phase.json`)."""

import argparse
from pathlib import Path

from selvla.core import atomic, strict_json
from selvla.core.bench import provenance
from selvla.core.constants import VIEWS
from selvla.sim import TASK_NAMES, get_task_spec, run_expert
from selvla.sim import decisions as decision_map
from selvla.sim.decision_figure import write_figure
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
    _add_measurements(verbs)
    args = parser.parse_args(argv)
    if args.verb == "decisions":
        return _decisions(args)
    if args.verb == "world-phase":
        return _world_phase(args)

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


def _add_measurements(verbs: argparse._SubParsersAction) -> None:
    decisions = verbs.add_parser(
        "decisions", help="measure where the hidden variable decides and which views show it"
    )
    decisions.add_argument("--tasks", nargs="+", default=list(TASK_NAMES))
    decisions.add_argument("--seeds", type=int, default=12, help="paired training seeds")
    decisions.add_argument("--test-seeds", type=int, default=6, help="paired held-out seeds")
    decisions.add_argument("--size", type=int, default=64, help="image size for the probe")
    decisions.add_argument("--out", default="results/decision_map", help="writes OUT.json, .png")
    decisions.add_argument(
        "--recheck",
        action="store_true",
        help="no rollouts: compare OUT.json's measured stages with the current oracle rules",
    )
    world = verbs.add_parser(
        "world-phase", help="agreement of the world-state phase with the expert's"
    )
    world.add_argument("--tasks", nargs="+", default=list(TASK_NAMES))
    world.add_argument("--seeds", type=int, default=50, help="clean expert rollouts per task")
    world.add_argument("--noise-seeds", type=int, default=20, help="rollouts under joint noise")
    world.add_argument("--sigma", type=float, default=0.05, help="joint noise, normalised units")
    world.add_argument("--out", default="results/world_phase.json")


def _decisions(args: argparse.Namespace) -> int:
    for task in args.tasks:
        get_task_spec(task)
    out = Path(args.out)
    if args.recheck:
        return _recheck(out)
    size = check_image_size(args.size)
    result: dict = {}
    for task in args.tasks:
        result[task] = decision_map.task_map(task, args.seeds, args.test_seeds, size)
        print(f"{task}: rule gaps {result[task]['rule_gaps'] or 'none'}")
        for row in result[task]["stages"]:
            print(
                f"  {row['stage']:2d} {row['phase']:12s} action {row['action_mm']:7.1f} mm "
                f"start {row['start_mm']:6.1f} mm goal {row['goal_mm'] or 0:6.1f} mm "
                f"decides {row['decides']!s:5s} shows {row['shows']}"
            )
    result["_thresholds"] = decision_map.thresholds()
    result["_meta"] = provenance()
    atomic.write_json(out.with_suffix(".json"), result)
    write_figure(result, out.with_suffix(".png"))
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.png')}")
    return 0


def _world_phase(args: argparse.Namespace) -> int:
    for task in args.tasks:
        get_task_spec(task)
    result: dict = {}
    for task in args.tasks:
        result[task] = decision_map.world_phase_agreement(
            task, args.seeds, args.noise_seeds, args.sigma
        )
        print(task, strict_json.dumps(result[task]))
    result["_meta"] = provenance()
    atomic.write_json(args.out, result)
    print(f"wrote {args.out}")
    return 0


def _recheck(out: Path) -> int:
    result = decision_map.recheck(strict_json.loads(out.with_suffix(".json").read_text()))
    result["_meta"] = {**result["_meta"], "rechecked": provenance()}
    for task in result:
        if not task.startswith("_"):
            print(f"{task}: rule gaps {result[task]['rule_gaps'] or 'none'}")
    atomic.write_json(out.with_suffix(".json"), result)
    write_figure(result, out.with_suffix(".png"))
    print(f"rewrote {out.with_suffix('.json')} and {out.with_suffix('.png')}")
    return 0
