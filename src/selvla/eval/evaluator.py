"""`Evaluator.run(policy) -> results`: every requested task, its files and the summary.

Owns the evaluation folder layout:

    OUT/results.json  OUT/results.md   sub-task success with Wilson 95% intervals
    OUT/timeline_<task>.png            router weights vs oracle labels, first episodes
    OUT/video_<task>_<seed>.mp4        first trials with the router weights drawn on them
    OUT/timelines_<task>.npz           the logged arrays behind the plot

Knows the sim only through `selvla.sim` (`make_env`, `get_task_spec`) and the policy only
as an `InferencePolicy`.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from selvla.core import atomic
from selvla.core.constants import PHASES
from selvla.core.errors import CheckpointError, InvalidValueError, check_name
from selvla.core.inference import InferencePolicy
from selvla.eval.report import summarize, summarize_task, to_markdown
from selvla.eval.rollout import EVAL_SEED_START, RolloutConfig, TrialResult, rollout_task
from selvla.eval.timeline import TimelineEpisode, plot_timelines
from selvla.eval.video import annotate, write_video

if TYPE_CHECKING:
    from selvla.model.policy import LoadedPolicy


@dataclass
class Evaluator:
    """Closed-loop evaluation of one policy on `tasks`, writing into `out_dir`."""

    tasks: tuple[str, ...]
    rollout: RolloutConfig
    out_dir: Path
    progress: bool = True
    make_env: Callable[..., gym.Env] | None = None
    task_spec: Callable[[str], Any] | None = None

    def __post_init__(self) -> None:
        if self.make_env is None or self.task_spec is None:
            from selvla.sim import TASK_NAMES, get_task_spec, make_env

            self.make_env = self.make_env or make_env
            self.task_spec = self.task_spec or get_task_spec
            self.tasks = tuple(check_name("task", t, TASK_NAMES) for t in self.tasks)
        self.out_dir = Path(self.out_dir)

    def run(self, policy: InferencePolicy, meta: dict[str, Any] | None = None) -> dict[str, Any]:
        assert self.make_env is not None and self.task_spec is not None
        per_task: dict[str, dict[str, Any]] = {}
        for task in self.tasks:
            spec = self.task_spec(task)
            episodes, seconds = rollout_task(
                policy,
                task,
                self.rollout,
                make_env=self.make_env,
                max_steps=int(spec.max_steps),
                prompt=str(spec.prompt),
                progress=self.progress,
            )
            summary = summarize_task(task, tuple(spec.subtasks), episodes)
            summary["seconds"] = seconds
            summary["prompt"] = str(spec.prompt)
            summary["files"] = self._write_task_files(task, episodes)
            per_task[task] = summary
        results = summarize(per_task)
        results["rollout"] = {
            **{k: v for k, v in vars(self.rollout).items() if k != "views"},
            "views": list(self.rollout.views),
        }
        results["meta"] = meta or {}
        results["time"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        atomic.write_json(self.out_dir / "results.json", results)
        atomic.write_text(self.out_dir / "results.md", to_markdown(results))
        return results

    def _write_task_files(self, task: str, episodes: list[TrialResult]) -> list[str]:
        """The timeline plot and arrays of the first trials, then their videos; returns the file
        names written."""
        logged = [e for e in episodes[: self.rollout.timeline_trials] if len(e.oracle)]
        files = self._write_timelines(task, logged) if logged else []
        for episode in episodes[: self.rollout.record_trials]:
            if episode.frames:
                files.append(self._write_video(task, episode).name)
        return files

    def _write_timelines(self, task: str, logged: list[TrialResult]) -> list[str]:
        arrays: list[TimelineEpisode] = [
            {"weights": e.weights, "oracle": e.oracle, "phase": e.phase, "seed": e.seed}
            for e in logged
        ]
        path = plot_timelines(
            arrays, self.out_dir / f"timeline_{task}.png", title=f"{task}: router vs oracle"
        )
        npz = self.out_dir / f"timelines_{task}.npz"
        with atomic.atomic_path(npz) as tmp, open(tmp, "wb") as f:
            # allow_pickle is numpy's default, spelled out so that the type checker does not
            # match the array names below against that bool parameter.
            np.savez_compressed(
                f,
                allow_pickle=True,
                **{
                    f"{key}_{a['seed']}": value
                    for a in arrays
                    for key, value in (
                        ("weights", a["weights"]),
                        ("oracle", a["oracle"]),
                        ("phase", a["phase"]),
                    )
                },
            )
        return [path.name, npz.name]

    def _write_video(self, task: str, episode: TrialResult) -> Path:
        frames = []
        for t, views in enumerate(episode.frames):
            done = [k for k, v in episode.subtask_success.items() if v]
            text = f"{task} seed {episode.seed} t={t} {PHASES[int(episode.phase[t])]}" + (
                f" | done: {', '.join(done)}" if t == len(episode.frames) - 1 else ""
            )
            weights = episode.weights[t] if np.isfinite(episode.weights[t]).all() else None
            frames.append(annotate(views, weights, episode.oracle[t], text))
        return write_video(self.out_dir / f"video_{task}_{episode.seed}.mp4", frames)


def check_unseen_seeds(run: Path, record: dict[str, Any], config: RolloutConfig) -> None:
    """Refuse evaluation seeds that were training seeds of `run` (its `read_run` record)."""
    seeds = set(range(config.seed_start, config.seed_start + config.trials))
    overlap = sorted(seeds & set(record.get("data", {}).get("seeds", [])))
    if overlap:
        raise InvalidValueError(
            f"evaluation seeds {overlap[:5]} were training seeds of {run}; evaluate on unseen "
            f"layouts (--seed-start {EVAL_SEED_START} or above)"
        )


def with_noise_temperature(policy: "LoadedPolicy", temperature: float) -> "LoadedPolicy":
    """`policy` sampling from noise scaled by `temperature` (`PolicyConfig.noise_temperature`,
    validated there); a routed pi0 has no such setting and is refused."""
    from selvla.model.policy import Policy

    if not isinstance(policy, Policy):
        raise InvalidValueError(
            f"noise_temperature={temperature}: a setting of SelVLA's own policy; this run "
            f"holds a {type(policy).__name__}, which samples pi0's noise as it was trained"
        )
    policy.config = replace(policy.config, noise_temperature=float(temperature))
    return policy


def check_privileged_signal(run: Path, record: dict[str, Any], privileged: bool) -> None:
    """Refuse a `privileged` policy's run (its `read_run` record) trained on another signal than
    the one the simulator now gives (older runs: the episode's hidden bit, where the env reports
    the hidden variable as sensed at each step)."""
    from selvla.data.layout import PRIVILEGED_NAME

    if privileged and record.get("data", {}).get("privileged") != PRIVILEGED_NAME:
        raise CheckpointError(
            f"run {run} trained its privileged policy on the episode's hidden bit (a collection "
            f"from before the per-step signal, {PRIVILEGED_NAME!r}); the simulator now gives the "
            "hidden variable as sensed at each step. Retrain it on a new collection"
        )


def run_image_size(run: Path, record: dict[str, Any], policy: "LoadedPolicy") -> int:
    """The side to render a run's views at: the one its data had (its `read_run` record), else
    (older runs) the side its policy encodes."""
    from selvla.model.policy import encoded_image_size

    size = record.get("image_size") or encoded_image_size(policy)
    if not size:
        raise CheckpointError(
            f"run {run} does not record the image size it was trained at, and its "
            f"{policy.config.name} policy resizes any image: no size to render at"
        )
    return int(size)


def evaluate_run(
    run_dir: str | Path,
    tasks: tuple[str, ...] | str = "all",
    *,
    out_dir: str | Path | None = None,
    progress: bool = True,
    device: str = "cpu",
    policy_step: int | None = None,
    noise_temperature: float | None = None,
    **rollout: Any,
) -> dict[str, Any]:
    """Evaluate the exported policy of a training run folder (the final one, or the one
    exported at `policy_step`, also while the run still trains): SelVLA's own or a routed pi0
    (`load_policy`).

    Reads the run's resolved config for the image size and the training seeds, refuses
    evaluation seeds that overlap them, and writes into `out_dir` (default `RUN/eval`).
    `rollout` holds `RolloutConfig` fields (trials, num_envs, execute_steps,
    temporal_ensemble, ...). `noise_temperature` replaces the policy's own
    (`PolicyConfig.noise_temperature`; SelVLA's policy only) for this evaluation.
    """
    from selvla.model.policy import load_policy
    from selvla.sim import TASK_NAMES
    from selvla.train.run_folder import policy_dir, read_run

    run = Path(run_dir)
    record = read_run(run, policy_step)
    names = TASK_NAMES if tasks == "all" else ((tasks,) if isinstance(tasks, str) else tasks)
    names = tuple(check_name("task", t, TASK_NAMES) for t in names)
    policy = load_policy(policy_dir(run, policy_step), device=device)
    if noise_temperature is not None:
        policy = with_noise_temperature(policy, noise_temperature)
    config = RolloutConfig(
        image_size=run_image_size(run, record, policy),
        views=tuple(policy.config.views),
        **rollout,
    )
    check_unseen_seeds(run, record, config)
    check_privileged_signal(run, record, policy.config.privileged)
    evaluator = Evaluator(names, config, Path(out_dir) if out_dir else run / "eval", progress)
    meta = {
        "run": str(run),
        "policy_step": policy_step,
        "train": record["train"],
        "policy_config": policy.config.to_dict(),
    }
    return evaluator.run(policy, meta=meta)
