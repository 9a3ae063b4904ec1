"""The end-to-end pipeline as resumable, timed stages: collect → label → train (per preset) →
evaluate (per preset and task), and the open-loop probe (held-out demonstrations, per preset).
`selvla demo` and `selvla bench table1` are thin layers over it.

Owns the work-folder layout and the stage markers:

    ROOT/data/                         the collected dataset (its own resume: `collect`), or
                                       `data_dir` when pipelines share one
    ROOT/dagger_rollouts/, dagger_data/  with `dagger_policy`: that policy's rollouts labelled
                                       by the recovering expert, and the demonstrations and
                                       rollouts merged (what is trained on then)
    ROOT/heldout/                      demonstrations on unseen layouts (open-loop probe)
    ROOT/runs/<preset>/                training run folders (their own resume: `--resume`), or
                                       `runs_dir`/<preset> when pipelines share them
    ROOT/eval/<preset>/<task>/         evaluation outputs per preset and task
    ROOT/stages/<stage>.json           written when a stage finishes: seconds + its result

A stage whose marker exists is skipped on a rerun, so an interrupted study continues where it
stopped; a stage interrupted midway resumes through its own mechanism. With a `record` folder
(kept apart from the root, e.g. committed beside the results) a study also outlives its root:

    RECORD/pipeline.json               the settings, as in the root
    RECORD/data.json                   the fingerprints of the demonstrations it trained on
    RECORD/stages/, RECORD/eval/       each finished preset's markers and evaluation results
    RECORD/runs/<preset>/config.json   the config each preset trained with
    RECORD/presets/<preset>.json       written last: the sha256 of each of the preset's files

A fresh root collects the demonstrations again, checks them against the fingerprints,
restores every preset the record holds whole, and goes on with the presets still to do. Knows
the parts only through their library entry points.
"""

import fcntl
import hashlib
import json
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from selvla.core import atomic
from selvla.core.bench import provenance
from selvla.core.errors import InvalidValueError, check_name
from selvla.data.collect import DART_NOISE, DART_TASKS, CollectPlan, collect, noise_among
from selvla.data.dataset import Dataset
from selvla.data.fingerprint import fingerprint
from selvla.data.layout import check_codec
from selvla.data.merge import merge
from selvla.data.sim_expert import SimExpert
from selvla.data.writer import WriterConfig
from selvla.eval.dagger import DAGGER_FIRST_SEED, DaggerExpert
from selvla.eval.evaluator import evaluate_run
from selvla.eval.offline import HELDOUT_SEED_START, action_error_by_phase
from selvla.eval.rollout import (
    EVAL_SEED_START,
    EXECUTE_STEPS,
    TEMPORAL_ENSEMBLE,
    RolloutConfig,
)
from selvla.labeling.commands import perturb_source
from selvla.model import Policy
from selvla.sim import TASK_NAMES
from selvla.sim.tasks import label_rule_id
from selvla.train.checkpoint import latest
from selvla.train.config import TrainConfig, train_config
from selvla.train.run_folder import CONFIG_FILE, config_differences, saved_config
from selvla.train.trainer import POLICY_DIR, train


@dataclass(frozen=True)
class PipelineConfig:
    """One pipeline run.

    Attributes:
        root: work folder.
        tasks: sim task names.
        episodes_per_task: expert demonstrations collected per task.
        image_size: rendered image side (must match the model size's image_size).
        presets: training presets (`selvla.train.TRAIN_PRESETS`), trained one after another.
        train_overrides: `TrainConfig` fields applied to every preset (steps, size, ...).
        trials: evaluation episodes per task.
        num_envs: parallel eval envs.
        collect_workers: expert processes collecting the demonstrations (`ExpertPool`; the
            datasets are the same for any number).
        execute_steps: steps between policy queries (with `temporal_ensemble` None: actions
            executed per predicted chunk), in evaluation and DAgger rollouts.
        temporal_ensemble: ACT's temporal ensembling coefficient m there
            (`RolloutConfig.temporal_ensemble`, the default execution); None =
            receding-horizon execution.
        gripper_newest: with temporal ensembling, the gripper command from the newest chunk
            (`RolloutConfig.gripper_newest`), in evaluation.
        noise_temperature: the sampler's noise scale for evaluation
            (`PolicyConfig.noise_temperature`); None = each policy's own.
        close_hold: control steps of a blocking close in evaluation
            (`RolloutConfig.close_hold`); 0 = none.
        record_trials: trials per task recorded as video.
        max_steps: evaluation episode cap; None = each task's own (tests shorten it).
        eval_seed_start: first closed-loop seed of every task: `EVAL_SEED_START` (the test
            seeds) for a study, `VALIDATION_SEED_START` to choose recipes and checkpoints.
        codec: video codec of the collected datasets (`selvla.data.layout.CODECS`). Lossless by
            default: evaluation feeds the policy raw renders, and h264 training frames differed
            from them by 3.4-4.5 grey levels on average (p99 18-41) on the RGB views.
        action_noise: DART σ of the training demonstrations (`CollectPlan.action_noise`; by
            default `DART_NOISE`); the held-out demonstrations are always clean.
        noise_tasks: the tasks whose training demonstrations get that noise (by default
            `DART_TASKS`); None = every task. Both are kept as `noise_among` reads them for
            `tasks`: the noise only on those of these tasks the pipeline runs.
        early_close: recovery demonstrations (`CollectPlan.early_close`): the chance of an
            early close before each object's first grasp; the held-out ones are always clean.
        grasp_settle: control steps the expert stands still at each grasp pose before closing
            (`CollectPlan.grasp_settle`), in the training and the held-out demonstrations and
            in the labels of a DAgger round.
        data_dir: the training dataset's folder; None = ROOT/data. Pipelines that differ only
            in what they train share one (the competence arms).
        runs_dir: the folder of the training runs; None = ROOT/runs. Pipelines that differ only
            in how they evaluate share one (train in one of them only).
        dagger_policy: a trained policy's folder (`<run>/policy`): one DAgger round before
            training. The policy drives `dagger_episodes` rollouts per task (layouts from
            `DAGGER_FIRST_SEED`, capped at `max_steps`), the recovering expert labels every
            state, and the preset trains on the demonstrations and the rollouts together.
            None = demonstrations only.
        dagger_episodes: rollouts per task of the DAgger round.
        dagger_gripper_label: where the rollouts' gripper labels come from
            (`DaggerExpert(gripper_label=...)`): "expert" or "executed".
        dagger_onto: the dataset the round's rollouts are merged onto: the data the driving
            policy was trained on, when that already holds an earlier round's rollouts (DAgger
            aggregates every round); None = the demonstrations.
        record: a folder that keeps a copy of each finished preset (see the module docstring)
            and restores it into a root that lacks it; None = none.
        progress: show progress bars.
    """

    root: Path
    tasks: tuple[str, ...]
    episodes_per_task: int
    image_size: int
    presets: tuple[str, ...]
    train_overrides: dict[str, Any] = field(default_factory=dict)
    trials: int = 50
    num_envs: int = 1
    collect_workers: int = 1
    execute_steps: int = EXECUTE_STEPS
    temporal_ensemble: float | None = TEMPORAL_ENSEMBLE
    gripper_newest: bool = False
    noise_temperature: float | None = None
    close_hold: int = 0
    record_trials: int = 1
    max_steps: int | None = None
    eval_seed_start: int = EVAL_SEED_START
    codec: str = "h264-lossless"
    action_noise: float = DART_NOISE
    noise_tasks: tuple[str, ...] | None = DART_TASKS
    early_close: float = 0.0
    grasp_settle: int = 0
    data_dir: Path | None = None
    runs_dir: Path | None = None
    dagger_policy: Path | None = None
    dagger_episodes: int = 50
    dagger_gripper_label: str = "expert"
    dagger_onto: Path | None = None
    record: Path | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        for task in self.tasks:
            check_name("task", task, TASK_NAMES)
        for preset in self.presets:
            config = train_config(preset, **self.train_overrides)
            size = config.policy_config().dims.image_size
            if size != self.image_size:
                raise InvalidValueError(
                    f"preset {preset!r} at size {config.size!r} reads {size} px images, the "
                    f"pipeline renders {self.image_size} px"
                )
        counts = {
            "episodes_per_task": self.episodes_per_task,
            "trials": self.trials,
            "dagger_episodes": self.dagger_episodes,
            "num_envs": self.num_envs,
            "collect_workers": self.collect_workers,
        }
        if bad := {name: n for name, n in counts.items() if n < 1}:
            raise InvalidValueError(f"{bad}: each must be ≥ 1")
        check_codec(self.codec)
        if self.record is not None and self.dagger_policy is not None:
            raise InvalidValueError(
                "record with dagger_policy: the record fingerprints the demonstrations, not the "
                "DAgger rollouts merged with them; run a DAgger round without a record"
            )
        for task in self.noise_tasks or ():
            check_name("noise task", task, TASK_NAMES)
        noise = noise_among(self.tasks, self.action_noise, self.noise_tasks)
        object.__setattr__(self, "action_noise", noise[0])
        object.__setattr__(self, "noise_tasks", noise[1])
        # Refuse a bad perturbation or coefficient now, not after collecting or training.
        CollectPlan(
            self.tasks,
            self.episodes_per_task,
            action_noise=self.action_noise,
            noise_tasks=self.noise_tasks,
            early_close=self.early_close,
            grasp_settle=self.grasp_settle,
        )
        RolloutConfig(
            execute_steps=self.execute_steps,
            temporal_ensemble=self.temporal_ensemble,
            gripper_newest=self.gripper_newest,
            close_hold=self.close_hold,
        )


HELDOUT_EPISODES = 10
"""Held-out demonstrations per task for the open-loop probe."""


class Pipeline:
    """Run stages of a `PipelineConfig`; each returns its result and records its time."""

    def __init__(self, config: PipelineConfig) -> None:
        self.config = config
        self.root = Path(config.root)
        self.data = self.root / "data" if config.data_dir is None else Path(config.data_dir)
        self.heldout = self.root / "heldout"
        self.dagger_rollouts = self.root / "dagger_rollouts"
        self.train_data = self.data if config.dagger_policy is None else self.root / "dagger_data"
        """What the presets train on: the demonstrations, or with a DAgger round the
        demonstrations and its rollouts merged."""

    def claim(self) -> None:
        """Record this config in ROOT/pipeline.json (and the record's), or refuse a folder made
        with another one: its stage markers would otherwise pass off old results as this
        config's."""
        mine = json.loads(json.dumps(self._describe()))
        with ExitStack() as locks:
            for folder in self._folders():  # check both before claiming either
                locks.enter_context(_locked(folder))
                path = folder / "pipeline.json"
                if path.exists() and (theirs := json.loads(path.read_text())) != mine:
                    keys = mine.keys() | theirs.keys()
                    diff = ", ".join(sorted(k for k in keys if theirs.get(k) != mine.get(k)))
                    other = "another --record" if folder != self.root else "another folder"
                    raise InvalidValueError(
                        f"{folder} holds a pipeline run with other settings ({diff}); rerun "
                        f"with those settings to resume it, or choose {other}"
                    )
            for folder in self._folders():
                if not (folder / "pipeline.json").exists():
                    atomic.write_json(folder / "pipeline.json", mine)

    def _folders(self) -> tuple[Path, ...]:
        """The root, and the record if there is one."""
        record = self.config.record
        return (self.root,) if record is None else (self.root, Path(record))

    def preset_stages(self, preset: str) -> list[str]:
        """The stages that make `preset` finished: trained, evaluated on every task, probed."""
        tasks = self.config.tasks
        return [f"train_{preset}", *(f"eval_{preset}_{t}" for t in tasks), f"offline_{preset}"]

    def _preset_files(self, preset: str) -> list[Path]:
        """What a finished preset restores into a root, relative to it: its stage markers and
        each task's evaluation results."""
        stages = [Path("stages") / f"{name}.json" for name in self.preset_stages(preset)]
        evaluations = [self.eval_dir(preset, t).relative_to(self.root) for t in self.config.tasks]
        return stages + [folder / "results.json" for folder in evaluations]

    @staticmethod
    def _recorded_config(preset: str) -> Path:
        """Where the record keeps the config `preset` trained with (relative to the record)."""
        return Path("runs") / preset / CONFIG_FILE

    def restore(self) -> list[str]:
        """Check the collected demonstrations against the record (`check_data`), then copy into
        the root every preset the record holds whole and the root lacks: an earlier
        invocation's, perhaps on another machine, that then counts as finished here. Refuses a
        preset whose recorded files are missing or altered, or that was trained with another
        config than this pipeline's. Returns the presets restored; [] without a record."""
        if self.config.record is None:
            return []
        self.check_data()
        record = Path(self.config.record)
        restored = []
        for manifest in sorted((record / "presets").glob("*.json")):
            preset, files = manifest.stem, _manifest_files(manifest)
            if (altered := _first_altered(record, files, missing=True)) is not None:
                raise InvalidValueError(
                    f"{record / altered}: missing or altered since {manifest} recorded it; "
                    f"restore it from the repository, or delete that manifest to train {preset} "
                    "again"
                )
            self.check_run(preset, (record / self._recorded_config(preset)).parent)
            del files[self._recorded_config(preset)]  # checked, never copied: no run is here
            if (altered := _first_altered(self.root, files, missing=False)) is not None:
                raise InvalidValueError(
                    f"{self.root / altered} differs from what {manifest} recorded: {preset} was "
                    f"run under {self.root} too; use another root to restore it"
                )
            copied = [file for file in files if not (self.root / file).exists()]
            for file in copied:
                atomic.write_bytes(self.root / file, (record / file).read_bytes())
            restored += [preset] if copied else []
        return restored

    def check_data(self) -> dict[str, str]:
        """The fingerprints (`selvla.data.fingerprint`) of the demonstrations and the held-out
        demonstrations, written to the record or checked against it: every preset of a record
        trains on the same demonstrations. Both must be collected. {} without a record."""
        if self.config.record is None:
            return {}
        record = Path(self.config.record)
        mine = {"data": fingerprint(self.data), "heldout": fingerprint(self.heldout)}
        with _locked(record):
            path = record / "data.json"
            if not path.exists():
                if any((record / "presets").glob("*.json")):
                    raise InvalidValueError(
                        f"{path} is missing: the presets recorded in {record} cannot be checked "
                        "against these demonstrations; restore it from the repository"
                    )
                atomic.write_json(path, mine)
                return mine
        theirs = json.loads(path.read_text())
        if theirs != mine:
            raise InvalidValueError(
                f"the demonstrations collected under {self.root} ({mine}) differ from those the "
                f"presets in {record} trained on ({theirs}): the collection changed (code, "
                "settings, renderer or encoder); start a new --record, or collect with the "
                "code and machine that made it"
            )
        return mine

    def record_preset(self, preset: str) -> None:
        """Copy a finished preset from the root into the record, then its manifest (each
        file's sha256) last, so a record interrupted midway holds no half preset. A preset the
        record holds already (restored here, or recorded before) must match it. Nothing
        without a record."""
        if self.config.record is None:
            return
        record = Path(self.config.record)
        manifest = record / "presets" / f"{preset}.json"
        files = self._preset_files(preset)
        if manifest.exists():
            recorded = _manifest_files(manifest)
            ours = {file: recorded[file] for file in files}
            if (altered := _first_altered(self.root, ours, missing=True)) is not None:
                raise InvalidValueError(
                    f"{self.root / altered} differs from what {manifest} recorded: {preset} was "
                    f"run again under {self.root}; record it in another --record"
                )
            return
        sources = {file: self.root / file for file in files}
        sources[self._recorded_config(preset)] = self.run_dir(preset) / CONFIG_FILE
        for file, source in sources.items():
            atomic.write_bytes(record / file, source.read_bytes())
        digests = {str(file): _sha256(record / file) for file in sources}
        atomic.write_json(manifest, {"files": digests})

    def _describe(self) -> dict[str, Any]:
        c = self.config
        described = {
            "tasks": list(c.tasks),
            "episodes_per_task": c.episodes_per_task,
            "image_size": c.image_size,
            "train_overrides": c.train_overrides,
            "trials": c.trials,
            "execute_steps": c.execute_steps,
            "max_steps": c.max_steps,
            "eval_seed_start": c.eval_seed_start,
            "codec": c.codec,
            "data_dir": None if c.data_dir is None else str(c.data_dir),
            "runs_dir": None if c.runs_dir is None else str(c.runs_dir),
        }
        # Only when set, so that roots claimed before the field existed (receding horizon)
        # still resume.
        if c.temporal_ensemble is not None:
            described["temporal_ensemble"] = c.temporal_ensemble
        if c.noise_temperature is not None:
            described["noise_temperature"] = c.noise_temperature
        if c.gripper_newest:
            described["gripper_newest"] = True
        if c.close_hold:
            described["close_hold"] = c.close_hold
        if c.action_noise:
            described["action_noise"] = c.action_noise
        if c.noise_tasks is not None:
            described["noise_tasks"] = list(c.noise_tasks)
        if c.early_close:
            described["early_close"] = c.early_close
        if c.grasp_settle:
            described["grasp_settle"] = c.grasp_settle
        if c.dagger_policy is not None:
            onto = {} if c.dagger_onto is None else {"onto": str(c.dagger_onto)}
            if c.dagger_gripper_label != "expert":
                onto["gripper_label"] = c.dagger_gripper_label
            described["dagger"] = {
                "policy": str(c.dagger_policy),
                "episodes": c.dagger_episodes,
                **onto,
            }
        return described

    def stage(self, name: str, work: Callable[[], Any]) -> dict[str, Any]:
        """Run `work` unless stage `name` already finished; returns its marker record
        {"stage", "seconds", "finished", "commit", "result"}.

        Several invocations may share one root (e.g. disjoint presets on separate cores): a stage
        another process is running is refused, never run twice at once.
        """
        marker = self.root / "stages" / f"{name}.json"
        if marker.exists():
            return {**json.loads(marker.read_text()), "skipped": True}
        marker.parent.mkdir(parents=True, exist_ok=True)
        with open(marker.with_suffix(".lock"), "w") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise InvalidValueError(
                    f"stage {name!r} of {self.root} is running in another process; wait for it "
                    "to finish (its marker appears in stages/), then rerun"
                ) from None
            if marker.exists():  # finished by another process just before the lock was ours
                return {**json.loads(marker.read_text()), "skipped": True}
            started = time.perf_counter()
            result = work()
            record = {
                "stage": name,
                "seconds": time.perf_counter() - started,
                "finished": time.time(),
                "commit": provenance()["commit"],
                "result": result,
            }
            atomic.write_json(marker, record)
        return record

    def times(self) -> dict[str, float]:
        """Seconds of every finished stage, by name."""
        return {name: record["seconds"] for name, record in self._markers().items()}

    def commits(self) -> dict[str, str | None]:
        """The commit of the code that ran every finished stage, by name."""
        return {name: record.get("commit") for name, record in self._markers().items()}

    def wall_clock(self) -> dict[str, float]:
        """First start to last finish over every finished stage (Unix seconds), whichever
        process ran it: the elapsed time of the whole study, unlike the sum of `times()` when
        stages ran side by side."""
        spans = [
            (record["finished"] - record["seconds"], record["finished"])
            for record in self._markers().values()
        ]
        start, end = min(a for a, _ in spans), max(b for _, b in spans)
        return {"start": start, "end": end, "seconds": end - start}

    def stage_result(self, name: str) -> dict[str, Any]:
        """The result recorded by stage `name`, {} if it has not finished."""
        return self.stage_results().get(name, {})

    def stage_results(self) -> dict[str, dict[str, Any]]:
        """The result of every finished stage, by name (one read of the markers)."""
        return {name: record["result"] for name, record in self._markers().items()}

    def _markers(self) -> dict[str, dict[str, Any]]:
        records = {}
        for path in sorted((self.root / "stages").glob("*.json")):
            record = json.loads(path.read_text())
            # Markers written before "finished" was recorded: the file's own write time.
            record.setdefault("finished", path.stat().st_mtime)
            records[path.stem] = record
        return records

    def collect(self) -> dict[str, Any]:
        """The training demonstrations: `episodes_per_task` per task from seed 0."""
        c = self.config
        return self.stage(
            "collect",
            lambda: self._collect(
                self.data,
                c.tasks,
                c.episodes_per_task,
                first_seed=0,
                action_noise=c.action_noise,
                noise_tasks=c.noise_tasks,
                early_close=c.early_close,
            ),
        )

    def collect_heldout(self, episodes_per_task: int = HELDOUT_EPISODES) -> dict[str, Any]:
        """Demonstrations on unseen layouts for the open-loop probe (`selvla.eval.offline`)."""
        return self.stage(
            "collect_heldout",
            lambda: self._collect(
                self.heldout, self.config.tasks, episodes_per_task, HELDOUT_SEED_START
            ),
        )

    def _collect(
        self,
        out: Path,
        tasks: tuple[str, ...],
        episodes_per_task: int,
        first_seed: int,
        action_noise: float = 0.0,
        noise_tasks: tuple[str, ...] | None = None,
        early_close: float = 0.0,
    ) -> dict[str, Any]:
        size = self.config.image_size
        out.parent.mkdir(parents=True, exist_ok=True)
        # A dataset may be shared (`data_dir`): a second pipeline waits for the first to finish
        # collecting it, then finds it complete, instead of writing into it at the same time.
        with open(out.with_name(f".{out.name}.lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            expert = SimExpert()
            try:
                report = collect(
                    out,
                    CollectPlan(
                        tasks,
                        episodes_per_task,
                        first_seed,
                        action_noise=action_noise,
                        noise_tasks=noise_tasks,
                        early_close=early_close,
                        grasp_settle=self.config.grasp_settle,
                    ),
                    expert,
                    WriterConfig(image_size=(size, size), codec=self.config.codec),
                    progress=self.config.progress,
                    workers=self.config.collect_workers,
                )
            finally:
                expert.close()
        # The oracle camera-label rule of the code that ran this stage (a study reports it).
        return {
            "episodes": report.episodes,
            "frames": report.frames,
            "label_rule": label_rule_id(tasks),
        }

    def dagger(self) -> dict[str, Any]:
        """The DAgger round of `dagger_policy` (its rollouts, then the merge), as two stages;
        {} without one. The demonstrations must be collected first."""
        config = self.config
        driver = config.dagger_policy
        if driver is None:
            return {}
        size = config.image_size
        writer = WriterConfig(image_size=(size, size), codec=config.codec)

        def rollouts() -> dict[str, Any]:
            policy = Policy.from_pretrained(driver).eval()
            expert = DaggerExpert(
                policy,
                execute_steps=config.execute_steps,
                max_steps=config.max_steps,
                gripper_label=config.dagger_gripper_label,
                temporal_ensemble=config.temporal_ensemble,
            )
            plan = CollectPlan(
                config.tasks,
                config.dagger_episodes,
                DAGGER_FIRST_SEED,
                grasp_settle=config.grasp_settle,
                keep_failed=True,
            )
            try:
                report = collect(
                    self.dagger_rollouts, plan, expert, writer, progress=config.progress
                )
            finally:
                expert.close()
            return {"episodes": report.episodes, "frames": report.frames}

        done = self.stage("dagger_rollouts", rollouts)
        merged = self.stage(
            "dagger_merge",
            lambda: {
                "episodes": merge(
                    self.train_data,
                    [config.dagger_onto or self.data, self.dagger_rollouts],
                    writer,
                    config.progress,
                )
            },
        )
        return {"rollouts": done["result"], "merged": merged["result"]}

    def perturb_labels(self, flip: float = 0.1, shift_s: float = 0.5) -> dict[str, Any]:
        """Add the `noisy` label source (oracle labels with flipped bits and shifted phase
        boundaries) for the labeling study, through the labeling part's `perturb_source`."""

        def work() -> dict[str, Any]:
            perturb_source(self.data, "oracle", "noisy", flip, shift_s, overwrite=True)
            return {"flip": flip, "shift_s": shift_s}

        return self.stage("label_noisy", work)

    def run_dir(self, preset: str) -> Path:
        runs = self.root / "runs" if self.config.runs_dir is None else Path(self.config.runs_dir)
        return runs / preset

    def train_config(self, preset: str) -> TrainConfig:
        """What this pipeline trains `preset` with: the preset and `train_overrides`."""
        return train_config(preset, **self.config.train_overrides)

    def check_run(self, preset: str, run: Path | None = None) -> None:
        """Refuse a run of `preset` (by default its run folder; a record's copy of its config)
        trained with another config than this pipeline's (e.g. an older recipe's run in a
        shared `runs_dir`): its results would pass for this config's."""
        run = self.run_dir(preset) if run is None else run
        saved = saved_config(run, "train it with `selvla train`")
        mine = self.train_config(preset)
        differ = config_differences(saved, mine)
        if differ:
            there, here = saved.to_dict(), mine.to_dict()
            shown = "; ".join(f"{k}: {there[k]!r} there, {here[k]!r} here" for k in differ)
            raise InvalidValueError(
                f"{run} was trained with another config than this pipeline's ({shown}); "
                "evaluate it with the settings it was trained with, or choose another folder"
            )

    def train(self, preset: str) -> dict[str, Any]:
        def work() -> dict[str, Any]:
            run = self.run_dir(preset)
            config = self.train_config(preset)
            result = train(
                config,
                self.train_data,
                run,
                resume=latest(run) is not None,
                progress=self.config.progress,
            )
            return {
                "steps": result.steps,
                "metrics": result.metrics,
                "total_seconds": result.total_seconds,
            }

        return self.stage(f"train_{preset}", work)

    def evaluate(self, preset: str, task: str, policy_step: int | None = None) -> dict[str, Any]:
        """Closed-loop evaluation of a trained preset's final policy, or of the policy it
        exported at `policy_step` (`TrainConfig.export_every`)."""
        suffix = "" if policy_step is None else f"_step{policy_step}"

        def work() -> dict[str, Any]:
            self.check_run(preset)
            results = evaluate_run(
                self.run_dir(preset),
                (task,),
                out_dir=self.eval_dir(preset, task, policy_step),
                policy_step=policy_step,
                progress=self.config.progress,
                trials=self.config.trials,
                seed_start=self.config.eval_seed_start,
                num_envs=self.config.num_envs,
                execute_steps=self.config.execute_steps,
                temporal_ensemble=self.config.temporal_ensemble,
                gripper_newest=self.config.gripper_newest,
                close_hold=self.config.close_hold,
                noise_temperature=self.config.noise_temperature,
                record_trials=self.config.record_trials,
                max_steps=self.config.max_steps,
            )
            summary = results["tasks"][task]
            return {k: v for k, v in summary.items() if k != "episodes"}

        return self.stage(f"eval_{preset}_{task}{suffix}", work)

    def offline(self, preset: str, stride: int = 4) -> dict[str, Any]:
        """Open-loop action error of a trained preset on the held-out demonstrations."""

        def work() -> dict[str, Any]:
            policy = Policy.from_pretrained(self.run_dir(preset) / POLICY_DIR).eval()
            dataset = Dataset(self.heldout, policy.config.views, policy.config.horizon)
            return action_error_by_phase(policy, dataset, stride=stride)

        return self.stage(f"offline_{preset}", work)

    def eval_dir(self, preset: str, task: str, policy_step: int | None = None) -> Path:
        folder = self.root / "eval" / preset / task
        return folder if policy_step is None else folder / f"step_{policy_step:06d}"

    def run_all(self) -> dict[str, dict[str, Any]]:
        """The closed-loop stages in order (what the demo runs): collect, then train and evaluate
        every preset; returns {preset: {task: summary}}."""
        self.claim()
        self.collect()
        self.dagger()
        out: dict[str, dict[str, Any]] = {}
        for preset in self.config.presets:
            self.train(preset)
            out[preset] = {t: self.evaluate(preset, t)["result"] for t in self.config.tasks}
        return out


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """Hold `folder`'s claim lock: invocations sharing a root or a record write its settings
    and fingerprints one at a time."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".claim.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _manifest_files(manifest: Path) -> dict[Path, str]:
    """A record manifest's files (relative to the record) and their sha256."""
    files = json.loads(manifest.read_text())["files"]
    return {Path(file): digest for file, digest in files.items()}


def _first_altered(folder: Path, digests: dict[Path, str], missing: bool) -> Path | None:
    """The first file of `digests` (relative to `folder`) whose sha256 differs, or that is
    absent where `missing` counts absence as altered; None when every file there matches."""
    for file, digest in digests.items():
        path = folder / file
        if (not path.is_file() and missing) or (path.is_file() and _sha256(path) != digest):
            return file
    return None
