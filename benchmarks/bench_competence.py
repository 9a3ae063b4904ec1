"""`selvla bench competence`: the learner levers of issue 11, one at a time against the recipe.

Trains and evaluates every arm of `selvla.study.competence.ARMS` closed-loop on the validation
seeds and writes `results/competence_ablation.{json,md}`; `--test-arm ARM` measures the arm
chosen from that table once on the test seeds instead (`..._test.{json,md}`). `--preset
privileged` measures the skill ceiling (`results/competence_ablation_privileged*.{json,md}`).
Resumable by stage under `--root`; invocations with disjoint `--arms` may share a root. Each
arm evaluated here also gets its trials written to `results/<name>_trials/<arm>.json`, one
`selvla eval --task all` file, which a later `--earlier ARM=FILE` pairs a new arm with after
the run folders are gone.

`--final PRESET=STEM:ARM` (and `--final-test`, the same on test seeds) runs nothing: it joins
the final recipe's results per preset from the ablations that measured it,
`results/STEM.json`'s arm ARM, into `results/competence.{json,md}`.
"""

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from selvla.core import atomic
from selvla.core.bench import (
    parse_named_paths,
    project_root,
    results_stem_error,
    write_results,
)
from selvla.core.errors import InvalidValueError
from selvla.study import competence
from selvla.study.earlier import trials_file

TRIALS = 20
"""Validation trials per task: an arm 10 points better than the recipe on 60 paired trials is
outside the bootstrap interval's noise only when trials agree; more trials cost ~3 s each."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench competence", description=__doc__)
    p.add_argument("--root", default="runs/competence", help="work folder (data, arms, markers)")
    p.add_argument("--arms", nargs="+", default=list(competence.ARMS), help="arms to run")
    p.add_argument("--test-arm", help="measure this arm once on the test seeds")
    p.add_argument("--trials", type=int, default=TRIALS, help="closed-loop trials per task")
    p.add_argument("--episodes", type=int, help="recipe's demonstrations per task (default 50)")
    p.add_argument("--steps", type=int, help="recipe's training steps (default 10000)")
    p.add_argument("--preset", default=competence.Recipe.preset, help="the preset measured")
    p.add_argument("--tasks", nargs="+", help="default: every task")
    p.add_argument(
        "--no-curves",
        action="store_true",
        help="skip the success-vs-steps curves (one evaluation per exported policy)",
    )
    p.add_argument(
        "--results",
        help="results file name under results/ (default: competence_ablation, "
        "competence_ablation_<preset> for another preset, with _test for --test-arm; "
        "competence with --final)",
    )
    p.add_argument(
        "--final-evals",
        nargs="+",
        default=[],
        metavar="PRESET=PATH",
        help="with --final: each preset's validation evaluation, for the paired differences: "
        "its folder (ROOT/arms/ARM/eval/PRESET, <task>/results.json in it) or its trials file "
        "(results/<name>_trials/<arm>.json)",
    )
    for flag, seeds in (("--final", "validation"), ("--final-test", "test")):
        p.add_argument(
            flag,
            nargs="+",
            default=[],
            metavar="PRESET=STEM:ARM",
            help=f"join the final recipe's results on {seeds} seeds: PRESET "
            f"({', '.join(competence.FINAL_PRESETS)}) from arm ARM of results/STEM.json",
        )
    p.add_argument(
        "--earlier",
        nargs="+",
        default=[],
        metavar="ARM=FILE",
        help="read arm ARM's results from FILE, an earlier `selvla eval --task all` of its run "
        "on the same seeds (e.g. recipe=results/grasps_privileged.json), instead of training "
        "and evaluating it here: its paired differences still hold",
    )
    p.add_argument(
        "--before",
        nargs="+",
        default=[],
        metavar="ARM=FILE",
        help="pair arm ARM, trained and evaluated here, with FILE, an earlier `selvla eval --task "
        "all` of its run on the same seeds made with other code (e.g. before a change to the "
        "simulator): what that change did to the same arm",
    )
    p.add_argument(
        "--collect-workers",
        type=int,
        default=1,
        help="expert processes collecting each dataset (the datasets are the same for any number)",
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if args.results is not None and (why := results_stem_error(args.results)) is not None:
        parser().error(why)
    if args.final or args.final_test:
        return join_final(args)
    full = competence.Recipe(preset=args.preset)
    recipe = replace(full, episodes_per_task=args.episodes or full.episodes_per_task)
    if args.steps:
        steps = {"steps": args.steps, "checkpoint_every": min(500, args.steps)}
        recipe = replace(recipe, train={**recipe.train, **steps})
    tasks = competence.check_tasks(args.tasks)
    reduced = recipe != full or args.trials < TRIALS or len(tasks) < len(competence.TASK_NAMES)
    test = args.test_arm is not None
    setups = competence.arm_setups(
        Path(args.root),
        [args.test_arm] if test else args.arms,
        recipe,
        args.trials,
        tasks,
        test=test,
        collect_workers=args.collect_workers,
        progress=not args.no_progress,
    )
    earlier, before = _arm_files(args.earlier, "--earlier"), _arm_files(args.before, "--before")
    setups = competence.with_earlier_results(setups, earlier)
    competence.check_before(setups, before)
    results = competence.run_arms(setups)
    seeds = competence.seed_range(args.trials, test=test)
    payload = competence.competence_payload(
        setups, results, recipe, seeds, reduced, curves=not args.no_curves, before=before
    )
    # Another preset (the privileged ceiling) writes its own file beside the recipe's.
    name = "competence_ablation"
    name += "" if args.preset == competence.Recipe.preset else f"_{args.preset}"
    name = args.results or name + ("_test" if test else "")
    write_table(name, payload, competence.competence_markdown(payload))
    for setup in setups:
        if setup.earlier is None:
            path = project_root() / "results" / f"{name}_trials" / f"{setup.name}.json"
            print(f"wrote {trials_file(setup.pipeline, path)}", file=sys.stderr)
    return 0


def _arm_files(items: list[str], flag: str) -> dict[str, Path]:
    """{ARM: FILE} of `ARM=FILE` items."""
    out = {}
    for item in items:
        arm, sep, file = item.partition("=")
        if not sep or not file:
            parser().error(f"{flag} {item!r}: expected ARM=FILE")
        out[arm] = Path(file)
    return out


def join_final(args: argparse.Namespace) -> int:
    """`--final` / `--final-test`: results/competence.{json,md} from measured ablations."""
    parts = [_final_sources(args.final, "--final"), _final_sources(args.final_test, "--final-test")]
    try:
        evals = parse_named_paths(args.final_evals, "--final-evals")
    except ValueError as error:
        parser().error(str(error))
    payload = competence.final_payload(*parts, evals)
    return write_table(args.results or "competence", payload, competence.final_markdown(payload))


def write_table(name: str, payload: dict[str, Any], markdown: str) -> int:
    """results/NAME.json (with provenance) and results/NAME.md; the table on stderr."""
    write_results(name, payload)
    atomic.write_text(project_root() / "results" / f"{name}.md", markdown)
    print(markdown, file=sys.stderr)
    return 0


def _final_sources(items: list[str], flag: str) -> dict[str, tuple[str, dict[str, Any], str]]:
    """{PRESET: (STEM, results/STEM.json's payload, ARM)} of `PRESET=STEM:ARM` items."""
    out = {}
    for item in items:
        preset, _, rest = item.partition("=")
        stem, _, arm = rest.partition(":")
        if not (preset and stem and arm):
            raise InvalidValueError(f"{flag} {item!r}: expected PRESET=STEM:ARM")
        if results_stem_error(stem) is not None:
            raise InvalidValueError(
                f"{flag} {item!r}: STEM must name a file under results/ (letters, digits, _, -)"
            )
        if preset in out:
            raise InvalidValueError(f"{flag} {item!r}: {preset} is given twice")
        path = project_root() / "results" / f"{stem}.json"
        if not path.is_file():
            raise InvalidValueError(f"{flag} {item!r}: {path} does not exist")
        out[preset] = (stem, json.loads(path.read_text()), arm)
    return out
