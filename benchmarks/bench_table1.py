"""`selvla bench table1`: the paper's Table I and long-horizon figure, in simulation.

Collects demonstrations of every task, trains every study preset (the five Table I columns,
the `privileged` skill ceiling, the sigmoid router, and the paper's router without labels and
on noisy labels) with the competence recipe, evaluates each on unseen seeds, and writes
`results/table1.json`, `results/table1.md` and `results/long_horizon.png`. One resumable
command: every stage leaves a marker under `--root`, so rerunning it continues where it
stopped; `--record` carries the finished presets to another root or machine. `--reduced` runs
a small version for planning (clearly labelled as such in every output); its per-stage times
are in the results. Thin: the work lives in `selvla.study.table1`.
"""

import argparse
import time
from pathlib import Path

from selvla.study.table1 import FULL, REDUCED, STUDY_PRESETS, run_table1


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench table1", description=__doc__.split("\n\n")[0])
    p.add_argument("--root", default="runs/table1", help="work folder (data, runs, markers)")
    p.add_argument("--reduced", action="store_true", help=f"small planning run: {REDUCED}")
    p.add_argument("--episodes", type=int, help=f"demos per task (full: {FULL['episodes']})")
    p.add_argument("--trials", type=int, help=f"eval trials per task (full: {FULL['trials']})")
    p.add_argument("--steps", type=int, help=f"training steps per preset (full: {FULL['steps']})")
    p.add_argument("--batch-size", type=int, default=FULL["batch_size"])
    p.add_argument("--size", default=FULL["size"])
    p.add_argument("--image-size", type=int, default=FULL["image_size"])
    p.add_argument(
        "--presets",
        nargs="+",
        default=list(STUDY_PRESETS),
        help="default: every study preset; invocations with disjoint presets share a --root",
    )
    p.add_argument("--tasks", nargs="+", default=None, help="default: every task")
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument(
        "--record",
        type=Path,
        help="keep a copy of each finished preset here and restore what it holds into --root: "
        "committed (results/table1_record), it carries the study to a fresh machine",
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str]) -> int:
    args = vars(parser().parse_args(argv))
    started = time.perf_counter()
    progress = not args.pop("no_progress")
    run_table1(Path(args.pop("root")), progress=progress, **args)
    print(f"table1 finished in {time.perf_counter() - started:.0f} s (this invocation)")
    return 0
