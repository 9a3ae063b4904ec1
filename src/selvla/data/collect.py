"""Collecting expert demonstrations into a dataset: the plan, seeds, skipping failures, resume.

Owns which seeds run and in what order: tasks one after another, seeds counting up from the
plan's first seed per task, an episode whose expert fails any sub-task skipped (its seed is
recorded as failed) unless the plan keeps failures (DAgger rollouts, where a policy acted and
the expert only labels). The plan and the seeds tried live in the writer's progress file, so a rerun
with the same plan continues where the last one stopped. The expert is injected, so this module
knows only the `Episode` it returns, not the simulator; it may run in worker processes
(`ExpertPool`), which changes how fast a dataset is collected, not what it holds.
"""

import json
import os
import time
from contextlib import closing
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from selvla.core.errors import DatasetError, InvalidValueError
from selvla.data import layout
from selvla.data.expert_pool import Expert, ExpertPool
from selvla.data.reader import DatasetReader
from selvla.data.writer import DatasetWriter, WriterConfig

DART_NOISE = 0.05
"""The default DART σ of the training demonstrations (normalised action units, ~13-19 mm RMS
at the tool), on `DART_TASKS` only: issue 11's per-task DART, which gained 14.2 points on the
skill ceiling and 13.9 on the router over clean demonstrations (validation seeds;
docs/competence.md)."""
DART_TASKS = ("battery_sorting", "valve_operation")
"""The tasks whose demonstrations get `DART_NOISE` by default. The wire's stay clean: DART on
every task cost the ceiling 20 points there."""


def noise_among(
    tasks: tuple[str, ...], action_noise: float, noise_tasks: tuple[str, ...] | None
) -> tuple[float, tuple[str, ...] | None]:
    """`(action_noise, noise_tasks)` for a collection of `tasks` only: the noise on those of
    `noise_tasks` (None = every task) among them, named as None when that is all of `tasks`;
    `(0.0, None)` when the noise is 0 or lands on none of them."""
    noisy = tasks if noise_tasks is None else tuple(t for t in tasks if t in noise_tasks)
    if not action_noise or not noisy:
        return 0.0, None
    return action_noise, None if set(noisy) == set(tasks) else noisy


@dataclass(frozen=True)
class CollectPlan:
    """What to collect.

    Attributes:
        tasks: task names, collected in this order.
        episodes_per_task: successful episodes wanted per task.
        first_seed: seeds per task count up from here.
        max_failures: give up on a task after this many failed seeds in a row.
        action_noise: DART: σ (normalised action units) of the noise the expert's executed
            joint targets get while its clean actions are recorded; 0 = clean demonstrations.
        noise_tasks: the tasks whose demonstrations get that noise, the others collected
            clean; None = every task.
        early_close: recovery demonstrations: the chance that the first grasp of an object is
            preceded by the gripper closing too early above it (`selvla.sim.EarlyClose`), the
            recovering expert labelling the way out; 0 = none. At most one of this and
            `action_noise`.
        grasp_settle: control steps the expert stands still at each grasp pose, the gripper
            open, before it closes (`selvla.sim.expert.ScriptedExpert`); 0 = none.
        keep_failed: keep an episode whatever its success (DAgger: the executed actions were a
            policy's, the recorded ones the expert's labels, and a failed rollout's labels are
            the ones that teach recovery); False skips an episode that failed any sub-task.
    """

    tasks: tuple[str, ...]
    episodes_per_task: int
    first_seed: int = 0
    max_failures: int = 20
    action_noise: float = 0.0
    noise_tasks: tuple[str, ...] | None = None
    early_close: float = 0.0
    grasp_settle: int = 0
    keep_failed: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(self.tasks))
        if not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise InvalidValueError(f"tasks must be distinct and non-empty, got {self.tasks}")
        if self.episodes_per_task < 1:
            raise InvalidValueError(f"episodes per task must be ≥ 1, got {self.episodes_per_task}")
        if self.max_failures < 1:
            raise InvalidValueError(f"max_failures must be ≥ 1, got {self.max_failures}")
        if not 0 <= self.action_noise < 1:
            raise InvalidValueError(
                f"action noise σ must be in [0, 1) normalised units, got {self.action_noise}"
            )
        if not 0 <= self.early_close <= 1:
            raise InvalidValueError(
                f"early-close probability must be in [0, 1], got {self.early_close}"
            )
        if not isinstance(self.grasp_settle, int) or self.grasp_settle < 0:
            raise InvalidValueError(
                f"grasp settle must be a whole number ≥ 0 of control steps, got "
                f"{self.grasp_settle!r}"
            )
        if self.noise_tasks is not None:
            object.__setattr__(self, "noise_tasks", tuple(self.noise_tasks))
            unknown = [t for t in self.noise_tasks if t not in self.tasks]
            if not self.action_noise or not self.noise_tasks or unknown:
                raise InvalidValueError(
                    f"noise tasks {list(self.noise_tasks)}: expected some of the plan's tasks "
                    f"{list(self.tasks)}, with an action noise > 0 (got {self.action_noise})"
                )
        if self.early_close and self.action_noise:
            raise InvalidValueError(
                f"action noise {self.action_noise} and early close {self.early_close}: choose "
                "one perturbation per collection"
            )

    def expert_options(self, task: str) -> dict[str, Any]:
        """The expert's keyword arguments for `task`: what perturbs its executed actions, how it
        grasps."""
        noisy = self.noise_tasks is None or task in self.noise_tasks
        return {
            "action_noise": self.action_noise if noisy else 0.0,
            "early_close": self.early_close,
            "grasp_settle": self.grasp_settle,
        }


@dataclass
class CollectReport:
    """What a collection did; `seconds` counts only this run's work."""

    root: str
    episodes: int
    frames: int
    resumed_from: int
    failed_seeds: dict[str, list[int]] = field(default_factory=dict)
    seconds: float = 0.0
    already_complete: bool = False


def collect(
    out: str | os.PathLike[str],
    plan: CollectPlan,
    expert: Expert,
    config: WriterConfig,
    overwrite: bool = False,
    progress: bool = True,
    workers: int = 1,
) -> CollectReport:
    """Run `expert` per the plan and write a finished dataset at `out`; resume when possible.

    `workers` > 1 runs the expert in that many processes (`ExpertPool`: it must pickle); the
    dataset is the same for any number."""
    root = Path(out)
    plan_json = _comparable({"plan": asdict(plan), "config": config.to_json()})
    done = _finished_collection(root)
    if done is not None and not overwrite:
        if done == _comparable(plan_json):
            reader = DatasetReader(root, cache_dir=None)
            return CollectReport(
                str(root), len(reader.episodes), reader.num_frames, len(reader.episodes),
                already_complete=True,
            )  # fmt: skip
        raise DatasetError(
            f"{root}: a finished dataset with another plan is there; pass --overwrite to "
            "replace it or choose another --out"
        )
    start = time.perf_counter()
    with (
        DatasetWriter(root, config, overwrite=overwrite) as writer,
        ExpertPool(expert, workers) as pool,
    ):
        state = writer.state
        if state and _with_defaults(state.get("plan")) != plan_json["plan"]:
            raise DatasetError(
                f"{writer.progress_path}: an unfinished collection with plan {state.get('plan')} "
                "is here; rerun with that plan to resume, or pass --overwrite"
            )
        if state and state.get("privileged") != layout.PRIVILEGED_NAME:
            raise DatasetError(
                f"{writer.progress_path}: an unfinished collection from before the per-frame "
                "privileged signal is here (its episodes hold the episode's hidden bit); pass "
                "--overwrite to start it again"
            )
        tasks_state: dict[str, Any] = state.get("tasks") or {
            task: {"collected": 0, "next_seed": plan.first_seed, "failed": []}
            for task in plan.tasks
        }
        resumed_from = len(writer.episodes)
        total = plan.episodes_per_task * len(plan.tasks)
        bar = tqdm(
            total=total, initial=resumed_from, desc="collect", unit="ep", disable=not progress
        )
        for task in plan.tasks:
            _collect_task(writer, pool, task, plan, plan_json["plan"], tasks_state, bar)
        bar.close()
        writer.finalize(collection=plan_json)
        frames = sum(r.length for r in writer.episodes)
        return CollectReport(
            str(root),
            len(writer.episodes),
            frames,
            resumed_from,
            {t: list(s["failed"]) for t, s in tasks_state.items()},
            time.perf_counter() - start,
        )


def _collect_task(
    writer: DatasetWriter,
    pool: ExpertPool,
    task: str,
    plan: CollectPlan,
    recorded_plan: dict[str, Any],
    tasks_state: dict[str, Any],
    bar: tqdm,
) -> None:
    """Collect `task`'s missing episodes from its next seed on, committing each kept episode
    with the seeds state (`tasks_state[task]`, updated in place)."""
    record = tasks_state[task]
    streak = 0
    episodes = pool.episodes(
        task, record["next_seed"], image_size=writer.config.image_size[0],
        views=writer.config.views, **plan.expert_options(task),
    )  # fmt: skip
    with closing(episodes):
        while record["collected"] < plan.episodes_per_task:
            seed, episode = next(episodes)
            bar.set_postfix(task=task, seed=seed)
            record["next_seed"] = seed + 1
            if plan.keep_failed or (episode.success and all(episode.success.values())):
                writer.state = _progress(recorded_plan, tasks_state)
                record["collected"] += 1
                writer.add_episode(episode)  # commits the episode and the seeds state
                bar.update(1)
                streak = 0
            else:
                record["failed"].append(seed)
                writer.save_state(_progress(recorded_plan, tasks_state))
                streak += 1
                if streak >= plan.max_failures:
                    raise DatasetError(
                        f"{task}: the expert failed {streak} seeds in a row (last {seed}); "
                        "committed episodes are kept, rerun to resume"
                    )


def _progress(plan: dict[str, Any], tasks_state: dict[str, Any]) -> dict[str, Any]:
    """The writer's progress state: the plan, the seeds state per task, and the privileged
    signal its episodes record (so that a resume never mixes two kinds)."""
    return {"plan": plan, "tasks": tasks_state, "privileged": layout.PRIVILEGED_NAME}


def _finished_collection(root: Path) -> dict[str, Any] | None:
    """The recorded plan of a finished dataset at `root`, {} if it has none, None if unfinished."""
    if not (root / layout.INFO_PATH).is_file() or (root / layout.PROGRESS_FILE).exists():
        return None
    path = root / layout.COLLECTION_PATH
    if not path.is_file():
        return {}
    recorded = json.loads(path.read_text())
    # settings added since it was written take their defaults
    if "config" in recorded:
        recorded["config"] = WriterConfig.from_json(recorded["config"]).to_json()
    if "plan" in recorded:
        recorded["plan"] = _with_defaults(recorded["plan"])
    return _comparable(recorded)


def _with_defaults(plan: dict[str, Any] | None) -> dict[str, Any] | None:
    """A recorded plan with the settings added since it was written at their defaults."""
    return None if plan is None else _comparable(asdict(CollectPlan(**plan)))


def _comparable(plan_json: dict[str, Any]) -> dict[str, Any]:
    """JSON round trip, so tuples and lists compare equal."""
    return json.loads(json.dumps(plan_json))
