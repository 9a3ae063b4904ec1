"""`selvla bench dagger_labels`: do DAgger's labels look like the demonstrations' labels?

Compares how the action labels move against the states (`selvla.data.label_stats`: the label's
lead over the arm, its step between frames and jumps over 0.1 rad, the gripper label against the
gripper's state, the phases) between datasets on disk (`--data NAME=DIR`, repeatable: the
demonstrations, an earlier DAgger round's rollouts) and fresh DAgger rollouts of `--policy`
labelled by the recovering expert as the code labels them now (`--rollouts` per task, layouts
from `DAGGER_FIRST_SEED`, the seeds the DAgger round uses; no training, no evaluation seeds).

Labels fit to train on sit near the demonstrations' numbers. Writes `results/<--results>.json`
(default dagger_labels) with every statistic per source and task.
"""

import argparse
import re
import sys
from pathlib import Path
from typing import Any

import torch

from selvla.core.bench import format_table, write_results
from selvla.data.label_stats import dataset_label_statistics, episode_label_statistics
from selvla.data.reader import DatasetReader
from selvla.eval.dagger import DAGGER_FIRST_SEED, DaggerExpert
from selvla.model.policy import load_policy
from selvla.sim import TASK_NAMES

DEFAULT_DATA = (
    "demos=runs/competence/data/50_h264-lossless",
    "dagger_v1=runs/competence/arms/dagger_finetune_v1/dagger_rollouts",
)
DEFAULT_POLICY = "runs/competence/arms/recipe/runs/router_wrist_prompt/policy"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench dagger_labels", description=__doc__)
    p.add_argument("--data", action="append", help=f"NAME=DIR (default: {' '.join(DEFAULT_DATA)})")
    p.add_argument("--policy", default=DEFAULT_POLICY, help="policy folder whose rollouts to label")
    p.add_argument("--rollouts", type=int, default=10, help="fresh rollouts per task; 0 = none")
    p.add_argument("--tasks", nargs="+", default=list(TASK_NAMES), choices=TASK_NAMES)
    p.add_argument("--results", default="dagger_labels", help="results file stem")
    return p


def parse_data(items: list[str]) -> dict[str, Path]:
    out = {}
    for item in items:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise ValueError(f"--data {item!r}: expected NAME=DIR")
        out[name] = Path(folder)
    return out


def fresh_rollouts(policy_dir: str, tasks: list[str], rollouts: int) -> dict[str, Any]:
    """`episode_label_statistics` of `rollouts` DAgger rollouts per task of the policy."""
    policy = load_policy(policy_dir)
    expert = DaggerExpert(policy)
    episodes = []
    try:
        for task in tasks:
            for seed in range(DAGGER_FIRST_SEED, DAGGER_FIRST_SEED + rollouts):
                episodes.append(expert(task, seed, views=tuple(policy.config.views)))
                print(f"{task} rollout {seed}: {len(episodes[-1])} frames", flush=True)
    finally:
        expert.close()
    return episode_label_statistics(episodes)


def table_rows(sources: dict[str, dict[str, Any]]) -> list[list[Any]]:
    rows = []
    for name, per_task in sources.items():
        for task, s in per_task.items():
            rows.append([
                name, task, s["frames"], s["phases"].get("approaching", 0.0),
                s["lead"]["joint_2"]["median"], s["step"]["joint_2"]["median"],
                s["step"]["joint_6"]["jumps"], s["step"]["joint_6"]["max"],
                s["gripper"]["open_label_closed_state"],
            ])  # fmt: skip
    return rows


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if args.rollouts < 0:
        parser().error(f"--rollouts {args.rollouts}: expected >= 0")
    if not re.fullmatch(r"[A-Za-z0-9_-]+", args.results):
        parser().error(f"--results {args.results!r}: expected a file stem of letters, digits, _, -")
    try:
        data = parse_data(args.data or list(DEFAULT_DATA))
    except ValueError as error:
        parser().error(str(error))
    torch.set_num_threads(1)
    sources: dict[str, dict[str, Any]] = {}
    for name, folder in data.items():
        per_task = dataset_label_statistics(DatasetReader(folder, cache_dir=None))
        sources[name] = {task: per_task[task] for task in args.tasks if task in per_task}
    if args.rollouts:
        sources["dagger_now"] = fresh_rollouts(args.policy, args.tasks, args.rollouts)
    header = ["source", "task", "frames", "approaching", "j2 lead med", "j2 step med",
              "j6 jumps", "j6 step max", "open label, closed"]  # fmt: skip
    print(format_table(header, table_rows(sources)))
    payload = {
        "what": "how action labels move against states, per label source and task "
        f"(selvla.data.label_stats); dagger_now: {args.rollouts} rollouts per task of "
        f"{args.policy} from layout {DAGGER_FIRST_SEED}, labelled by the recovering expert",
        "data": {name: str(folder) for name, folder in data.items()},
        "sources": sources,
    }
    print(f"wrote {write_results(args.results, payload)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
