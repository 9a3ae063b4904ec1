"""The run folder: its layout, its records, and the checks before a run may write into it.

    runs/<name>/config.json    format version, the resolved train config, data and model facts
    runs/<name>/log.jsonl      one metrics line every `log_every` steps
    runs/<name>/checkpoints/   resumable checkpoints (`selvla.train.checkpoint`)
    runs/<name>/policy/        the exported policy that `selvla eval --run` and `--init-from` load

Owns which config a resumed run continues with: the saved one, of which only the length may
change. Knows nothing of the training loop, the policy's structure or the dataset.
"""

import json
from pathlib import Path
from typing import Any

from selvla.core import atomic, strict_json
from selvla.core.errors import CheckpointError, InvalidValueError
from selvla.core.versioned import read_versioned_json
from selvla.train import checkpoint
from selvla.train.config import TrainConfig, train_config

RUN_FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
LOG_FILE = "log.jsonl"
POLICY_DIR = "policy"
"""The exported policy (EMA weights when EMA is on) that `selvla eval --run` loads."""
POLICY_STEPS_DIR = "policy_steps"
"""Policies exported during training (`TrainConfig.export_every`), one `step_XXXXXX` each."""


def exported_at(run_dir: Path, step: int) -> Path:
    """Where a run exports its policy of `step` (whether or not it did)."""
    return run_dir / POLICY_STEPS_DIR / f"step_{step:06d}"


def policy_dir(run_dir: Path, step: int | None = None) -> Path:
    """The exported policy of a run: the final one, or the one exported at `step`.

    Raises `InvalidValueError` naming the steps the run did export when `step` has none."""
    if step is None:
        return run_dir / POLICY_DIR
    path = exported_at(run_dir, step)
    if not path.is_dir():
        exported = sorted(p.name for p in (run_dir / POLICY_STEPS_DIR).glob("step_*"))
        raise InvalidValueError(
            f"run {run_dir} exported no policy at step {step}; it has {exported or 'none'} "
            "(train with export_every to keep intermediate policies)"
        )
    return path


def saved_config(run_dir: Path, hint: str = "") -> TrainConfig:
    """The train config a run folder records; `hint` says what to do if there is none."""
    record = read_versioned_json(run_dir / CONFIG_FILE, RUN_FORMAT_VERSION, hint)
    return TrainConfig.from_dict(record["train"])


def resolve_config(
    preset: str | None, overrides: dict[str, Any], run_dir: Path, *, resume: bool
) -> TrainConfig:
    """The config `selvla train` runs: `preset` with `overrides`, or the saved run's on resume.

    A resumed run keeps its saved length unless `overrides` sets `steps`. Without a preset it
    continues the saved config with `overrides` applied; any override that makes it another run
    is refused later, by `check_run_folder`.
    """
    saved = saved_config(run_dir) if resume and (run_dir / CONFIG_FILE).exists() else None
    if saved is not None:
        overrides = {"steps": saved.steps, **overrides}
    if preset is not None:
        return train_config(preset, **overrides)
    if saved is None:
        raise InvalidValueError("--preset is required (or --resume an existing --out)")
    return saved.replace(**overrides)


def config_differences(saved: TrainConfig, config: TrainConfig) -> list[str]:
    """The fields in which `config` differs from `saved`, in field order; [] when equal."""
    theirs = saved.to_dict()
    return [k for k, v in config.to_dict().items() if theirs[k] != v]


def check_run_folder(config: TrainConfig, run_dir: Path, *, resume: bool) -> Path | None:
    """Refuse a run that would overwrite or misread `run_dir`; return the checkpoint to resume.

    A fresh run needs a folder without a run in it. A resumed one needs the saved config, equal to
    `config` but for `steps`, and a newest checkpoint no further than `config.steps`; it returns
    None while the run has no checkpoint yet.
    """
    if not resume:
        if checkpoint.latest(run_dir) is not None or (run_dir / POLICY_DIR).exists():
            raise InvalidValueError(
                f"run folder {run_dir} already holds a run; pass --resume to continue it or "
                "choose another --out"
            )
        return None
    saved = saved_config(run_dir, "--resume: nothing to resume")
    # Only the length of a run may change on resume; anything else would not be a resume.
    diff = config_differences(saved.replace(steps=config.steps), config)
    if diff:
        raise InvalidValueError(f"--resume: config differs from the saved run in {diff}")
    latest = checkpoint.latest(run_dir)
    if latest is not None:
        step = checkpoint.check(latest)["step"]
        if step > config.steps:
            raise InvalidValueError(
                f"--resume: {run_dir} is already at step {step}, past steps={config.steps}; ask "
                "for at least that many steps"
            )
    return latest


def check_base_run(base_run: Path) -> Path:
    """The exported policy folder of `--init-from` run `base_run`; an error if it has none."""
    policy_dir = base_run / POLICY_DIR
    if not policy_dir.exists():
        raise CheckpointError(f"--init-from {base_run}: no exported policy at {policy_dir}")
    return policy_dir


def read_run(run_dir: str | Path, step: int | None = None) -> dict[str, Any]:
    """The resolved config a run folder records; a clear error if the policy asked for is not
    there: the final one (a finished run), or the one exported at `step` (also while the run
    still trains)."""
    run = Path(run_dir)
    record = read_versioned_json(
        run / CONFIG_FILE, RUN_FORMAT_VERSION, "train it with `selvla train`"
    )
    if step is not None:
        policy_dir(run, step)  # names the steps the run did export
    elif not (run / POLICY_DIR).exists():
        raise CheckpointError(f"run {run}: no exported policy yet (training unfinished?)")
    return record


def append_log(path: Path, row: dict[str, Any]) -> None:
    with open(path, "a") as f:
        f.write(strict_json.dumps(row) + "\n")


def truncate_log(path: Path, step: int) -> None:
    """Drop log lines past the resumed step, so a resumed run's log reads as one run."""
    if not path.exists():
        return
    rows = [line for line in path.read_text().splitlines() if line.strip()]
    kept = [line for line in rows if json.loads(line).get("step", 0) <= step]
    atomic.write_text(path, "".join(line + "\n" for line in kept))
