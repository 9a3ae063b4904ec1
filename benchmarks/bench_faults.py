"""`selvla bench faults`: closed-loop success when a sensor fails, with and without the watchdog.

For each trained run (`--run LABEL=RUN`, repeatable: the routed policy and, where one exists, a
static-fusion one) and each task, a clean cell and, on the task's deciding sensor and on a
non-deciding one, each fault kind of `--kinds` from `--onset` seconds (`selvla eval --fault`),
with the sensor watchdog off and on. `dropped` is a sensor that reports itself missing, so the
watchdog has nothing to add there (run once, with it on). `slow` is a healthy sensor slower
than the control loop, which the watchdog should keep: with `--frozen-after VIEW=N` the
watchdog cells count repeated frames of VIEW as `selvla eval --frozen-after` does (one setting
per results file). Every cell runs the same `--trials` seeds per task, so cells are paired seed
by seed.

Writes `results/faults.json` and `results/faults.md`: per cell the average sub-task success
with Wilson 95 % intervals per sub-task, the success retained against the clean cell, and how
often the watchdog masked the failed view (share of policy queries). Targets (issue 13): no fault
crashes a rollout; with the watchdog, a failed non-deciding sensor keeps ≥ 90 % of clean
success for the routed policy; whether routing degrades more gracefully than static fusion is
measured, not claimed. Every number is labelled with its run, trials and seeds. `--resume`
keeps the cells that results/NAME.json (or the results files it names, e.g. those of runs split
over several processes) already holds for the same runs and settings, and measures only the rest.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch

from selvla.core import atomic
from selvla.core.bench import format_table, project_root, write_results
from selvla.eval.report import summarize_task
from selvla.eval.rollout import (
    TEMPORAL_ENSEMBLE,
    VALIDATION_SEED_START,
    RolloutConfig,
    rollout_task,
)
from selvla.eval.wilson import rate_with_interval

DECIDING = {"battery_sorting": "thermal", "wire_selection": "tactile", "valve_operation": "thermal"}
"""The view that decides each task (README, the work cell; modality probe 1.00)."""
NON_DECIDING = {
    "battery_sorting": "tactile",
    "wire_selection": "thermal",
    "valve_operation": "tactile",
}
"""A routed view that does not decide the task: never active in the battery and wire tasks'
oracle rule; in the valve task tactile is active while grasping and turning, but the hidden
variable (which hose is hot) shows only in thermal."""
DEFAULT_RUN = "router_wrist_prompt=runs/competence/arms/recipe/runs/router_wrist_prompt"


def cells(task: str, kinds: list[str], onset: float) -> list[dict[str, Any]]:
    """The clean cell, then (role, kind, watchdog) cells of `task`."""
    out: list[dict[str, Any]] = [{"name": "clean", "role": None, "view": None, "kind": None,
                                  "watchdog": False, "faults": ()}]  # fmt: skip
    for role, view in (("deciding", DECIDING[task]), ("non-deciding", NON_DECIDING[task])):
        for kind in kinds:
            for watchdog in (True,) if kind == "dropped" else (False, True):
                name = f"{role} {view}:{kind}" + (" +watchdog" if watchdog else "")
                fault = f"{view}:{kind}@{onset:g}"
                out.append({"name": name, "role": role, "view": view, "kind": kind,
                            "watchdog": watchdog, "faults": (fault,)})  # fmt: skip
    return out


def run_cell(policy: Any, task: str, cell: dict[str, Any], args: argparse.Namespace) -> dict:
    from selvla.sim import get_task_spec, make_env

    spec = get_task_spec(task)
    config = RolloutConfig(
        trials=args.trials, seed_start=args.seed_start, num_envs=args.num_envs,
        image_size=args.image_size, views=tuple(policy.config.views),
        record_trials=0, timeline_trials=0, faults=cell["faults"], watchdog=cell["watchdog"],
        frozen_after=tuple(args.frozen_after) if cell["watchdog"] else (),
    )  # fmt: skip
    episodes, seconds = rollout_task(
        policy, task, config, make_env=make_env, max_steps=int(spec.max_steps),
        prompt=str(spec.prompt), progress=False,
    )  # fmt: skip
    summary = summarize_task(task, tuple(spec.subtasks), episodes)
    executed = min(config.execute_steps, policy.config.horizon)  # a short chunk replans sooner
    queries = sum(math.ceil(e.steps / executed) for e in episodes)
    flagged = sum(e.watchdog_flags.get(cell["view"], 0) for e in episodes) if cell["view"] else 0
    return {
        **{k: v for k, v in cell.items() if k != "faults"},
        "faults": list(cell["faults"]),
        "average": summary["average"],
        "subtasks": summary["subtasks"],
        "task_success": summary["task_success"],
        "per_seed": [sum(e.subtask_success.values()) for e in episodes],
        "watchdog_masked_share": flagged / queries if queries and cell["watchdog"] else None,
        "seconds": seconds,
    }


def parse_runs(specs: list[str]) -> dict[str, Path]:
    runs = {}
    for spec in specs:
        label, _, path = spec.partition("=")
        runs[label if path else Path(label).name] = Path(path or label)
    return runs


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench faults", description=__doc__)
    p.add_argument("--run", action="append", help=f"LABEL=RUN (default {DEFAULT_RUN})")
    p.add_argument(
        "--policy-step",
        type=int,
        help="evaluate the policy each run exported at this training step (export_every), "
        "not its final one; labelled so",
    )
    p.add_argument(
        "--checkpoint-step",
        type=int,
        help="evaluate the weights of each run's training checkpoint of this step (a run "
        "stopped before its end; EMA off only); labelled so",
    )
    p.add_argument("--tasks", nargs="+", default=list(DECIDING))
    p.add_argument("--kinds", nargs="+", default=["blackout", "frozen", "dropped", "noise", "slow"])
    p.add_argument(
        "--frozen-after",
        action="append",
        default=[],
        metavar="VIEW=N",
        help="in the watchdog cells, VIEW is frozen once a frame repeats N times in a row "
        "(as selvla eval --frozen-after; repeatable)",
    )
    p.add_argument("--onset", type=float, default=0.0, help="fault onset, seconds")
    p.add_argument("--trials", type=int, default=10, help="trials per task per cell")
    p.add_argument("--seed-start", type=int, default=VALIDATION_SEED_START)
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument(
        "--cells",
        nargs="+",
        help="only these cells, named as in the pooled table ('clean', 'deciding:blackout', "
        "'non-deciding:frozen +watchdog', ...); default every cell",
    )
    p.add_argument("--name", default="faults", help="results/NAME.{json,md}")
    p.add_argument(
        "--resume",
        nargs="*",
        metavar="FILE",
        help="keep the cells that results/FILE.json (default: NAME) holds for the same runs, "
        "policies, trials, seeds and onset; measure only the others",
    )
    return p


def load(run: Path, step: int | None, checkpoint: int | None) -> tuple[Any, dict[str, Any]]:
    """The run's policy (final, exported at `step`, or a checkpoint's weights) and its record."""
    from selvla.core.versioned import read_versioned_json
    from selvla.model import Policy
    from selvla.train.run_folder import CONFIG_FILE, RUN_FORMAT_VERSION, policy_dir, read_run

    if step is None and checkpoint is None:
        return Policy.from_pretrained(policy_dir(run)).eval(), read_run(run)
    # An unfinished run has no final policy yet, only what it exported or saved on the way.
    record = read_versioned_json(run / CONFIG_FILE, RUN_FORMAT_VERSION)
    if checkpoint is None:
        return Policy.from_pretrained(policy_dir(run, step)).eval(), record
    return checkpoint_policy(run, checkpoint, record), record


def checkpoint_policy(run: Path, step: int, record: dict[str, Any]) -> Any:
    """The policy of training checkpoint `step`: the run's policy config, the checkpoint's
    parameters and buffers (the normaliser's statistics among them)."""
    from safetensors.torch import load_file

    from selvla.model import Policy, PolicyConfig
    from selvla.model.profiling import synthetic_normalizer

    if record["train"].get("ema_decay"):
        raise SystemExit("--checkpoint-step: the run trains with EMA, whose weights it exports")
    # The normaliser's structure only (the training modes); load_state_dict sets its values.
    policy = Policy(PolicyConfig.from_dict(record["policy_config"]), synthetic_normalizer())
    weights = run / "checkpoints" / f"step_{step:06d}" / "model.safetensors"
    policy.load_state_dict(load_file(str(weights)), strict=True)
    return policy.eval()


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    torch.set_num_threads(1)
    runs = parse_runs(args.run or [DEFAULT_RUN])
    measured = {} if args.resume is None else earlier_cells(args)
    results: dict[str, Any] = {}
    for label, run in runs.items():
        policy, record = load(run, args.policy_step, args.checkpoint_step)
        step = args.checkpoint_step or args.policy_step or record["train"].get("steps")
        which = ("training checkpoint" if args.checkpoint_step else "policy exported"
                 if args.policy_step else "final policy")  # fmt: skip
        per_task: dict[str, list[dict]] = {}
        results[label] = {"run": str(run), "preset": record["train"].get("policy"),
                          "policy": f"{which} at step {step} of {record['train'].get('steps')}",
                          "tasks": per_task}  # fmt: skip
        for task in args.tasks:
            per_task[task] = []
            for cell in cells(task, args.kinds, args.onset):
                if args.cells and cell_key(cell) not in args.cells:
                    continue
                earlier = measured.get(cell_id(label, results[label], task, cell["name"]))
                if earlier is not None:
                    per_task[task].append(earlier)
                    continue
                started = time.perf_counter()
                per_task[task].append(run_cell(policy, task, cell, args))
                took = time.perf_counter() - started
                average = per_task[task][-1]["average"]
                print(f"{label} {task} {cell['name']}: {average:.2f} ({took:.0f} s)", flush=True)
                # Written after every cell, so that a stopped run keeps what it measured.
                write_payload(args, results, complete=False)
    write_payload(args, results, complete=True)
    return 0


def settings(args: argparse.Namespace) -> str:
    """The trials, seeds, onset, watchdog counts and execution every cell of one results file
    shares."""
    counts = ", ".join(args.frozen_after)
    return (
        f"{args.trials} trials per task per cell, seeds {args.seed_start}.."
        f"{args.seed_start + args.trials - 1} (validation seeds unless changed), fault onset "
        f"{args.onset:g} s, chunks temporally ensembled (m {TEMPORAL_ENSEMBLE}, a query every "
        "step)" + (f", the watchdog's own counts of repeated frames {counts}" if counts else "")
    )


def cell_id(label: str, run: dict[str, Any], task: str, name: str) -> tuple[str, ...]:
    """What makes two measured cells the same: the run (label, folder, policy), task, cell."""
    return label, run["run"], run["policy"], task, name


def earlier_cells(args: argparse.Namespace) -> dict[tuple[str, ...], dict[str, Any]]:
    """The cells that the `--resume` files hold, by `cell_id`. Without names, results/NAME.json
    (none yet: a fresh start); a named file that does not exist, or one measured with other
    trials, seeds, onset or execution, is refused."""
    found: dict[tuple[str, ...], dict[str, Any]] = {}
    for name in args.resume or [args.name]:
        path = project_root() / "results" / f"{name}.json"
        if not path.exists():
            if args.resume:
                raise SystemExit(f"--resume {name}: no results file {path}")
            continue
        payload = json.loads(path.read_text())
        if payload["what"] != settings(args):
            raise SystemExit(
                f"--resume: {path} holds cells of another setting ({payload['what']!r}); this "
                f"invocation's is {settings(args)!r}: pass the same --trials, --seed-start and "
                "--onset, or other files"
            )
        for label, run in payload["runs"].items():
            for task, task_cells in run["tasks"].items():
                found |= {cell_id(label, run, task, cell["name"]): cell for cell in task_cells}
    return found


def write_payload(args: argparse.Namespace, results: dict[str, Any], complete: bool) -> None:
    payload = {
        "what": settings(args),
        "complete": complete,
        "runs": results,
        "summary": summarize(results),
    }
    write_results(args.name, payload)
    markdown = to_markdown(payload, log=complete)
    atomic.write_text(project_root() / "results" / f"{args.name}.md", markdown)
    if complete:
        print(markdown)


def cell_key(cell: dict[str, Any]) -> str:
    """The cell's name without its view: what pools over tasks."""
    if cell["role"] is None:
        return "clean"
    return f"{cell['role']}:{cell['kind']}" + (" +watchdog" if cell["watchdog"] else "")


def summarize(results: dict[str, Any]) -> dict[str, Any]:
    """Per run and cell name pattern (role, kind, watchdog): success pooled over tasks, as
    sub-task successes / sub-task trials, and retained share of the clean cell's."""
    out: dict[str, Any] = {}
    for label, run in results.items():
        pooled: dict[str, list[int]] = {}
        for task_cells in run["tasks"].values():
            for cell in task_cells:
                key = cell_key(cell)
                won = sum(r["successes"] for r in cell["subtasks"].values())
                tried = sum(r["trials"] for r in cell["subtasks"].values())
                total = pooled.setdefault(key, [0, 0])
                total[0], total[1] = total[0] + won, total[1] + tried
        clean = pooled.get("clean", [0, 0])
        clean_rate = clean[0] / clean[1] if clean[1] else None
        out[label] = {
            key: {**rate_with_interval(*counts),
                  "retained": (counts[0] / counts[1] / clean_rate) if clean_rate else None}
            for key, counts in pooled.items()
        }  # fmt: skip
    return out


def to_markdown(payload: dict[str, Any], log: bool = True) -> str:
    """The pooled and per-task tables; `log` also prints the pooled one to stderr."""
    state = "" if payload["complete"] else " **Incomplete: the run stopped before every cell.**"
    lines = ["## Sensor faults in closed loop (`selvla bench faults`)", "",
             payload["what"] + "." + state, ""]  # fmt: skip
    for label, run in payload["runs"].items():
        lines += [f"### {label} (`{run['run']}`, {run['policy']})", "",
                  "| cell (pooled over tasks) | sub-task success [95 % CI] | retained vs clean |",
                  "|---|---|---|"]  # fmt: skip
        for key, rate in payload["summary"][label].items():
            low, high = rate["ci95"]
            kept = "—" if rate["retained"] is None else f"{100 * rate['retained']:.0f} %"
            counts = f"({rate['successes']}/{rate['trials']})"
            interval = f"[{100 * low:.0f}, {100 * high:.0f}]"
            lines.append(f"| {key} | {100 * rate['rate']:.1f} % {counts} {interval} | {kept} |")
        lines += [
            "",
            "| task | cell | average sub-task success | watchdog masked |",
            "|---|---|---|---|",
        ]
        for task, task_cells in run["tasks"].items():
            for cell in task_cells:
                share = cell["watchdog_masked_share"]
                masked = "—" if share is None else f"{100 * share:.0f} % of queries"
                lines.append(
                    f"| {task} | {cell['name']} | {100 * cell['average']:.1f} % | {masked} |"
                )
        lines.append("")
    rows = [[label, key, r["rate"], r["retained"]]
            for label, s in payload["summary"].items() for key, r in s.items()]  # fmt: skip
    if log:
        print(format_table(["run", "cell", "success", "retained"], rows), file=sys.stderr)
    return "\n".join(lines) + "\n"
