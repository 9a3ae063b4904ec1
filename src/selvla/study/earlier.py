"""An arm's results from an earlier evaluation of its run, read instead of running it again.

Run folders do not always outlive a session, and a competence arm's paired difference needs
the other arm's trials on the same seeds. An arm evaluated before, by `selvla eval --task all` on
its run (e.g. `results/grasps_privileged.json`, the privileged recipe on the validation seeds),
can stand in for training and evaluating it again, if it is that arm: its run folder ends in
`arms/<the arm that owns the run>/runs/<preset>`, it was trained with the arm's config, and it
was evaluated on the same seeds and trials with the same execution. Anything else is refused,
naming the difference. What the file cannot show is the data the run trained on (the train
config does not record the dataset); the run folder's name stands for it.

`trials_file` writes that file for an arm evaluated now, every task and trial in it, so that a
later session can pair a new arm with this one after its run folder is gone.
"""

import json
from pathlib import Path
from typing import Any

from selvla.core import atomic
from selvla.core.errors import InvalidValueError
from selvla.eval.report import summarize
from selvla.study.pipeline import Pipeline
from selvla.train.config import TrainConfig
from selvla.train.run_folder import config_differences


def earlier_results(path: Path, pipeline: Pipeline) -> dict[str, Any]:
    """The `selvla eval` results file at `path` ({"tasks": {task: summary}, "meta", "rollout"}),
    checked to be an evaluation of `pipeline`'s run with its settings."""
    try:
        results = json.loads(Path(path).read_text())
        meta, rollout, tasks = results["meta"], results["rollout"], results["tasks"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
        raise InvalidValueError(f"{path}: not a `selvla eval` results file ({error})") from error
    config = pipeline.config
    preset = config.presets[0]
    owner = Path(config.runs_dir or pipeline.root / "runs").parent.name
    tail = Path(meta["run"]).parts[-4:]
    if tail != ("arms", owner, "runs", preset):
        raise InvalidValueError(
            f"{path} evaluated the run {meta['run']}, not arm {owner!r}'s run of {preset!r} "
            f"(a folder ending in arms/{owner}/runs/{preset})"
        )
    differ = config_differences(TrainConfig.from_dict(meta["train"]), pipeline.train_config(preset))
    if differ:
        raise InvalidValueError(f"{path}: its run was trained with other {', '.join(differ)}")
    wanted = {
        "seed_start": config.eval_seed_start,
        "trials": config.trials,
        "execute_steps": config.execute_steps,
        "temporal_ensemble": config.temporal_ensemble,
        "max_steps": config.max_steps,
        "gripper_newest": config.gripper_newest,
        "close_hold": config.close_hold,
    }
    # What a file written before a setting existed did.
    predates = {"gripper_newest": False, "close_hold": 0}
    got = {k: rollout.get(k, predates.get(k)) for k in wanted}
    other = {k: (got[k], v) for k, v in wanted.items() if got[k] != v}
    if config.noise_temperature is not None:
        sampled = meta["policy_config"]["noise_temperature"]
        if sampled != config.noise_temperature:
            other["noise_temperature"] = (sampled, config.noise_temperature)
    missing = [t for t in config.tasks if t not in tasks]
    if other or missing:
        shown = "; ".join(
            f"{k}: {there!r} there, {here!r} here" for k, (there, here) in other.items()
        )
        raise InvalidValueError(
            f"{path}: evaluated otherwise ({shown or 'same settings'}"
            f"{'; tasks missing: ' + ', '.join(missing) if missing else ''})"
        )
    return results


def trials_file(pipeline: Pipeline, path: Path) -> Path:
    """Write to `path` the evaluation of `pipeline`'s preset on each of its tasks as one
    `selvla eval --task all` results file (each task's trials in it), the form
    `earlier_results` reads; returns `path`."""
    preset = pipeline.config.presets[0]
    files = {
        task: json.loads((pipeline.eval_dir(preset, task) / "results.json").read_text())
        for task in pipeline.config.tasks
    }
    first = next(iter(files.values()))
    joined = summarize({task: results["tasks"][task] for task, results in files.items()})
    atomic.write_json(path, {**joined, "rollout": first["rollout"], "meta": first["meta"]})
    return path
