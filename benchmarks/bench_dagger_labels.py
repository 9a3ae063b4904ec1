"""`selvla bench dagger_labels`: do DAgger's labels look like the demonstrations' labels?

Compares how the action labels move against the states (`selvla.data.label_stats`: the label's
lead over the arm, its step between frames and jumps over 0.1 rad, the gripper label against the
gripper's state, the phases) between datasets on disk (`--data NAME=DIR`, repeatable: the
demonstrations, an earlier DAgger round's rollouts) and fresh DAgger rollouts of `--policy`
labelled by the recovering expert as the code labels them now (`--rollouts` per task, layouts
from `DAGGER_FIRST_SEED`, the seeds the DAgger round uses; no training, no evaluation seeds).

Labels fit to train on sit near the demonstrations' numbers. `--fit NAME=POLICY` (repeatable)
also measures how well trained policies fit each source's labels open loop
(`selvla.eval.offline.action_error_by_phase` on every `--fit-stride`-th frame: tool-tip error in
mm, gripper error): a policy trained on rollouts whose labels contradict the demonstrations fits
the demonstrations worse than its control. Writes `results/<--results>.json` (default
dagger_labels) with every statistic per source and task.
"""

import argparse
import sys
from pathlib import Path
from typing import Any

import torch

from selvla.core.bench import (
    format_table,
    parse_named_paths,
    results_stem_error,
    write_results,
)
from selvla.data.dataset import Dataset
from selvla.data.label_stats import dataset_label_statistics, episode_label_statistics
from selvla.data.reader import DatasetReader
from selvla.eval.dagger import DAGGER_FIRST_SEED, DaggerExpert
from selvla.eval.offline import action_error_by_phase, select_metrics
from selvla.eval.rollout import TEMPORAL_ENSEMBLE
from selvla.model.policy import Policy, load_policy
from selvla.sim import TASK_NAMES

DEFAULT_DATA = (
    "demos=runs/competence/data/50_h264-lossless",
    "dagger=runs/competence/arms/dagger_finetune/dagger_rollouts",
)
DEFAULT_POLICY = "runs/competence/arms/recipe/runs/router_wrist_prompt/policy"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench dagger_labels", description=__doc__)
    p.add_argument("--data", action="append", help=f"NAME=DIR (default: {' '.join(DEFAULT_DATA)})")
    p.add_argument("--policy", default=DEFAULT_POLICY, help="policy folder whose rollouts to label")
    p.add_argument("--rollouts", type=int, default=10, help="fresh rollouts per task; 0 = none")
    p.add_argument("--tasks", nargs="+", default=list(TASK_NAMES), choices=TASK_NAMES)
    p.add_argument("--fit", action="append", default=[], help="NAME=POLICY_DIR to fit open loop")
    p.add_argument("--fit-stride", type=int, default=24, help="every this many frames, for --fit")
    p.add_argument("--results", default="dagger_labels", help="results file stem")
    return p


def open_loop_fit(policies: dict[str, Path], data: dict[str, Path], stride: int) -> dict:
    """{policy: {source: tool-tip error (mm) and gripper error, overall and per task}}."""
    out: dict[str, dict[str, Any]] = {}
    for name, folder in policies.items():
        policy = Policy.from_pretrained(folder).eval()
        out[name] = {}
        for source, root in data.items():
            dataset = Dataset(root, policy.config.views, policy.config.horizon)
            errors = action_error_by_phase(policy, dataset, stride=stride)
            keys = ("frames", "tool_tip_error_mm", "gripper_error")
            out[name][source] = select_metrics(errors, keys)
            fit = out[name][source]
            print(f"fit {name} on {source}: {fit['tool_tip_error_mm']:.1f} mm, gripper "
                  f"{fit['gripper_error']:.3f}", flush=True)  # fmt: skip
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
    if (why := results_stem_error(args.results)) is not None:
        parser().error(why)
    if args.fit_stride < 1:
        parser().error(f"--fit-stride {args.fit_stride}: expected >= 1")
    try:
        data = parse_named_paths(args.data or list(DEFAULT_DATA), "--data")
        fit = parse_named_paths(args.fit, "--fit")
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
        f"{args.policy} from layout {DAGGER_FIRST_SEED}, labelled by the recovering expert, "
        f"its chunks executed as `selvla eval` does by default (temporal ensembling, m "
        f"{TEMPORAL_ENSEMBLE}; receding horizon, 8 of 16, before 2026-12-18)",
        "data": {name: str(folder) for name, folder in data.items()},
        "sources": sources,
    }
    if fit:
        payload["fit"] = open_loop_fit(fit, data, args.fit_stride)
        payload["fit_policies"] = {name: str(folder) for name, folder in fit.items()}
        payload["fit_stride"] = args.fit_stride
    print(f"wrote {write_results(args.results, payload)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
