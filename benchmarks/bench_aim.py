"""`selvla bench aim`: where does each trained policy aim, at the expert's own states?

Open loop (`selvla.eval.aim_probe`): the expert runs each validation layout (seeds 300000..);
as every stage starts, and 8 frames into it, the policy's chunk is put through the arm's
kinematics and its end compared with where the expert's own actions lead at the same step. Per
stage: the RMS error (mm) along world x and y and the correlation of the policy's aim with the
expert's across layouts (1: it follows this layout's target; ~0: it goes where targets usually
are). The localisation half of a grasp or a press, measured without the closed loop. Writes
results/<--results>.{json,md}.
"""

import argparse
from typing import Any

from selvla.core import atomic
from selvla.core.bench import (
    format_table,
    markdown_table,
    parse_named_paths,
    project_root,
    results_stem_error,
    write_results,
)
from selvla.eval.aim_probe import aim_queries, probe_aim
from selvla.eval.rollout import VALIDATION_SEED_START
from selvla.model import Policy
from selvla.sim import TASK_NAMES
from selvla.sim.decisions import expert_rollout
from selvla.sim.env import WorkCellEnv
from selvla.train.run_folder import policy_dir, read_run

DEFAULT_RUN = "ceiling=runs/competence_privileged_sensed/arms/recipe/runs/privileged"
"""The skill ceiling's recipe on the per-step signal (`selvla bench competence --preset
privileged --arms recipe --root runs/competence_privileged_sensed`)."""

COLUMNS = ("rms_x_mm", "rms_y_mm", "r_x", "r_y", "spread_x_mm", "spread_y_mm")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench aim", description=__doc__)
    p.add_argument("--runs", nargs="+", default=[DEFAULT_RUN], metavar="LABEL=RUN")
    p.add_argument("--tasks", nargs="+", default=list(TASK_NAMES), choices=TASK_NAMES)
    p.add_argument("--seeds", type=int, default=20, help="layouts per task")
    p.add_argument("--seed-start", type=int, default=VALIDATION_SEED_START)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--results", default="aim_probe", help="results/<stem>.{json,md}")
    return p


def main(argv: list[str]) -> int:
    p = parser()
    args = p.parse_args(argv)
    if error := results_stem_error(args.results):
        p.error(error)
    try:
        runs = parse_named_paths(args.runs, "--runs")
    except ValueError as error:
        p.error(str(error))
    policies = {}
    for label, run in runs.items():
        read_run(run)  # a clear error for a folder that is not a finished run
        policies[label] = Policy.from_pretrained(policy_dir(run)).eval()
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    results: dict[str, Any] = {label: {} for label in policies}
    for task in args.tasks:
        env = WorkCellEnv(task, image_size=args.image_size)
        try:
            rollouts = [expert_rollout(env, seed) for seed in seeds]
        finally:
            env.close()
        for label, policy in policies.items():
            queries = aim_queries(rollouts, policy.config.horizon)
            results[label][task] = probe_aim(policy, task, queries)
    payload = {
        "seeds": f"validation seeds {seeds.start}..{seeds.stop - 1}, their own hidden values",
        "runs": {label: str(run) for label, run in runs.items()},
        "results": results,
    }
    write_results(args.results, payload)
    header = ["run", "task", "phase", "offset", *COLUMNS]
    rows = [
        [label, task, row["phase"], row["offset"], *(row[c] for c in COLUMNS)]
        for label, tasks in results.items()
        for task, stages in tasks.items()
        for row in stages
    ]
    print(format_table(header, rows))
    table = markdown_table(header, [[_cell(v) for v in row] for row in rows])
    text = (
        "# Where does the policy aim? (open loop, at the expert's states)\n\n"
        f"{payload['seeds']}; offset: frames into the stage; rms: the chunk's end against the "
        "expert's at the same step (mm, world axes); r: correlation of the two across layouts "
        "(— where the expert's aims spread < 5 mm); spread: the expert's own (mm).\n\n"
        + table
        + "\n"
    )
    atomic.write_text(project_root() / "results" / f"{args.results}.md", text)
    return 0


def _cell(value: Any) -> str:
    if value is None:
        return "—"
    return f"{value:.2f}" if isinstance(value, float) else str(value)
