"""`selvla bench policy_decisions`: does each trained policy take its task's decision?

Open loop on paired expert episodes (`selvla.eval.decision_probe`): the same validation layout
(seeds 300000..) with the hidden variable 0 and 1; at the first frames of every stage where only
a sensor can tell the two apart, the policy's chunk is scored correct when it follows its own
expert rather than the twin's. 50 % is a policy that ignores the deciding sensor. This is the
perception half of closed-loop success, measured without the manipulation half. Writes
results/NAME.{json,md} (`--results`, default policy_decisions); runs that do not exist are listed
as missing.
"""

import argparse
from pathlib import Path
from typing import Any

from selvla.core import atomic
from selvla.core.bench import (
    format_table,
    markdown_table,
    project_root,
    results_stem_error,
    write_results,
)
from selvla.core.errors import CheckpointError, InvalidValueError
from selvla.eval.decision_probe import decision_queries, paired_rollouts, probe_policy
from selvla.eval.report import format_rate
from selvla.eval.rollout import VALIDATION_SEED_START
from selvla.model import Policy
from selvla.sim import TASK_NAMES
from selvla.sim.tasks import task_spec
from selvla.train.run_folder import policy_dir, read_run

ARMS = "runs/competence/arms"
RUNS = {
    "recipe": f"{ARMS}/recipe/runs/router_wrist_prompt",
    "previous_action": f"{ARMS}/previous_action/runs/router_wrist_prompt",
    "demos_100": f"{ARMS}/demos_100/runs/router_wrist_prompt",
    "dart_0.05": f"{ARMS}/dart_0.05/runs/router_wrist_prompt",
    "delta_actions": f"{ARMS}/delta_actions/runs/router_wrist_prompt",
    "history_100": f"{ARMS}/history_100/runs/router_wrist_prompt",
    "steps_20k": f"{ARMS}/steps_20k/runs/router_wrist_prompt",
    "privileged history_100": "runs/competence_privileged/arms/history_100/runs/privileged",
    "rgb_only demos_100": "runs/competence_rgb_only/arms/demos_100/runs/rgb_only",
}
"""Default runs: the competence arms (`selvla bench competence`), the privileged ceiling and
the RGB-only control (`--preset privileged|rgb_only --arms ARM --root runs/competence_PRESET`)."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench policy_decisions", description=__doc__)
    p.add_argument("--runs", nargs="+", metavar="LABEL=PATH[@STEP]", help="run folders")
    p.add_argument("--tasks", nargs="+", default=list(TASK_NAMES))
    p.add_argument("--seeds", type=int, default=10, help="paired layouts per task")
    p.add_argument("--seed-start", type=int, default=VALIDATION_SEED_START)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--results", default="policy_decisions", help="results/NAME.{json,md}")
    return p


def run_table(runs: list[str] | None) -> dict[str, tuple[Path, int | None]]:
    """LABEL → (run folder, exported step or None for the final policy)."""
    table = {}
    for item in runs or [f"{label}={path}" for label, path in RUNS.items()]:
        label, _, rest = item.rpartition("=") if "=" in item else ("", "", item)
        path, _, at = rest.partition("@")
        table[label or Path(path).name] = (Path(path), int(at) if at else None)
    return table


def main(argv: list[str]) -> int:
    p = parser()
    args = p.parse_args(argv)
    if error := results_stem_error(args.results):
        p.error(error)
    policies, missing = {}, {}
    for label, (run, step) in run_table(args.runs).items():
        try:
            read_run(run, step)
        except (CheckpointError, InvalidValueError) as error:  # not trained (yet): say so
            missing[label] = str(error)
            continue
        policies[label] = (Policy.from_pretrained(policy_dir(run, step)).eval(), str(run), step)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    results: dict[str, Any] = {label: {} for label in policies}
    for task in args.tasks:
        pairs = paired_rollouts(task, seeds, args.image_size)
        stages = len(task_spec(task).phases)
        for label, (policy, _, _) in policies.items():
            queries = decision_queries(pairs, stages, policy.config.horizon)
            results[label][task] = probe_policy(policy, task, queries)
            print(f"{label} {task}: {format_rate(results[label][task]['decisions'])}")
    payload = {
        "seeds": f"validation seeds {seeds.start}..{seeds.stop - 1}, both hidden values",
        "runs": {label: {"path": p, "step": s} for label, (_, p, s) in policies.items()},
        "missing": missing,
        "results": results,
    }
    write_results(args.results, payload)
    header = ["run", *args.tasks]
    rows = [
        [label, *(format_rate(r[t]["decisions"]) for t in args.tasks)]
        for label, r in results.items()
    ]
    print(format_table(header, rows))
    table = markdown_table(header, rows)
    text = (
        "# Does the policy take the decision? (open loop, paired layouts)\n\n"
        f"{payload['seeds']}; a query per episode at each of the first frames of every stage "
        "that decides; correct: the chunk follows its own expert, not the twin's. 50 % = the "
        "deciding sensor ignored.\n\n" + table + "\n" + _missing(missing)
    )
    atomic.write_text(project_root() / "results" / f"{args.results}.md", text)
    return 0


def _missing(missing: dict[str, str]) -> str:
    if not missing:
        return ""
    return "\nNot measured (no policy yet):\n\n" + "".join(
        f"- {label}: {why}\n" for label, why in missing.items()
    )
