"""The competence ablation: which learner levers make a policy good enough at the tasks for
perception to decide the study (issue 11).

Every arm is the current recipe with one lever changed (or, named as such, the previous recipe:
every lever that won since undone), trained and evaluated closed-loop on the validation seeds
(`VALIDATION_SEED_START`..), never on the test seeds, and paired trial by trial with the recipe
(the same layouts), with a bootstrap 95% interval. Arms that differ from the recipe only in how
the policy is executed (execution steps, temporal ensembling) evaluate the recipe's trained
policy instead of training their own; arms that differ only in what they train share the
recipe's dataset. Every arm is a `Pipeline` under ROOT/arms/<arm>, so the whole ablation
resumes by stage, and invocations with disjoint `--arms` can share one root, one per core.

The final recipe is then measured once on the test seeds (`test_arm`): which arm that is, is
chosen by a person from the validation table, and the results say so. `final_payload` joins it,
per preset (`FINAL_PRESETS`), from the ablations that measured it.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from selvla.core.errors import InvalidValueError, check_name
from selvla.data.collect import DART_NOISE, DART_TASKS, noise_among
from selvla.eval.paired import paired_difference
from selvla.eval.report import format_counts, format_rate
from selvla.eval.rollout import (
    EVAL_SEED_START,
    EXECUTE_STEPS,
    TEMPORAL_ENSEMBLE,
    VALIDATION_SEED_START,
)
from selvla.sim import TASK_NAMES
from selvla.study.earlier import earlier_results
from selvla.study.pipeline import Pipeline, PipelineConfig
from selvla.study.report import eval_scores, paired_by_task, preset_summary, trial_scores
from selvla.train.trainer import POLICY_DIR


@dataclass(frozen=True)
class Recipe:
    """The recipe every arm changes one thing of.

    Attributes:
        preset: the training preset measured (`selvla.train.TRAIN_PRESETS`).
        episodes_per_task: demonstrations per task.
        train: `TrainConfig` overrides (size, steps, batch size, schedule) on the preset, which
            brings the recipe's levers (`selvla.train.config.RECIPE_POLICY`); its
            `export_every` is the spacing of the recipe's success-vs-steps curve.
        execute_steps / temporal_ensemble: how chunks are executed (`RolloutConfig`; by
            default temporally ensembled, a query every step).
        codec: video codec of the dataset (`selvla.data.layout.CODECS`).
        image_size: rendered image side.
        action_noise: DART σ of the demonstrations (0 = clean; by default `DART_NOISE`).
        noise_tasks: the tasks whose demonstrations get that noise (`CollectPlan.noise_tasks`;
            by default `DART_TASKS`); None = every task.
        early_close: chance of an early close before each object's first grasp in the
            demonstrations (`CollectPlan.early_close`; 0 = none).
        grasp_settle: control steps the demonstrations' expert stands still at each grasp pose
            before closing (`CollectPlan.grasp_settle`; 0 = none).
        max_steps: evaluation episode cap; None = each task's own (tests shorten it).
    """

    preset: str = "router_wrist_prompt"
    episodes_per_task: int = 50
    train: dict[str, Any] = field(
        default_factory=lambda: {
            "size": "cpu",
            "steps": 10_000,
            "batch_size": 32,
            "warmup_steps": 200,
            "checkpoint_every": 500,
            "export_every": 2500,
        }
    )
    execute_steps: int = EXECUTE_STEPS
    temporal_ensemble: float | None = TEMPORAL_ENSEMBLE
    codec: str = "h264-lossless"
    image_size: int = 64
    action_noise: float = DART_NOISE
    noise_tasks: tuple[str, ...] | None = DART_TASKS
    early_close: float = 0.0
    grasp_settle: int = 0
    max_steps: int | None = None

    def describe(self) -> dict[str, Any]:
        return {
            "preset": self.preset,
            "episodes_per_task": self.episodes_per_task,
            "train": self.train,
            "execute_steps": self.execute_steps,
            "temporal_ensemble": self.temporal_ensemble,
            "codec": self.codec,
            "image_size": self.image_size,
            "action_noise": self.action_noise,
            **({} if self.noise_tasks is None else {"noise_tasks": list(self.noise_tasks)}),
            "early_close": self.early_close,
            "grasp_settle": self.grasp_settle,
        }


@dataclass(frozen=True)
class Demonstrations:
    """What an arm's training demonstrations are (`PipelineConfig`'s fields of the same names);
    arms with equal ones share a dataset."""

    episodes_per_task: int
    codec: str
    action_noise: float
    noise_tasks: tuple[str, ...] | None
    early_close: float
    grasp_settle: int

    def of_tasks(self, tasks: Sequence[str]) -> "Demonstrations":
        """These demonstrations collected for `tasks` only (`noise_among`): the noise on those
        of its noise tasks among them, none if there are none."""
        action_noise, noise_tasks = noise_among(tuple(tasks), self.action_noise, self.noise_tasks)
        return replace(self, action_noise=action_noise, noise_tasks=noise_tasks)

    @property
    def folder(self) -> str:
        """The dataset's folder name under ROOT/data, e.g. `50_h264-lossless_early0.5` or
        `50_h264-lossless_dart0.05_battery_sorting+valve_operation`."""
        name = f"{self.episodes_per_task}_{self.codec}"
        if self.action_noise:
            name += f"_dart{self.action_noise:g}"
        if self.noise_tasks is not None:
            name += "_" + "+".join(self.noise_tasks)
        if self.early_close:
            name += f"_early{self.early_close:g}"
        if self.grasp_settle:
            name += f"_settle{self.grasp_settle}"
        return name


@dataclass(frozen=True)
class Arm:
    """One lever, as what it changes in the recipe.

    Attributes:
        about: what the lever is, for the report.
        train: `TrainConfig` overrides on top of the recipe's (`policy_overrides` included).
        rollout: closed-loop execution overrides (`execute_steps`, `temporal_ensemble`, None
            for receding horizon, `noise_temperature`, `gripper_newest`, `close_hold`).
        episodes_per_task: demonstrations per task; None = the recipe's.
        codec: the dataset's codec; None = the recipe's.
        early_close: recovery demonstrations (`CollectPlan.early_close`); None = the recipe's.
        action_noise: DART σ of the demonstrations (`CollectPlan.action_noise`); None = the
            recipe's.
        noise_tasks: the tasks whose demonstrations get that noise (`CollectPlan.noise_tasks`);
            None = the recipe's.
        grasp_settle: the demonstrations' settle at each grasp pose (`CollectPlan.grasp_settle`);
            None = the recipe's.
        curve_every: evaluate the run's exported policies every this many steps, the
            success-vs-steps curve the checkpoint is chosen from (a multiple of the recipe's
            `export_every`); 0 = the final policy only.
        dagger_from: one DAgger round (`PipelineConfig.dagger_policy`) with the final policy of
            this arm's run driving the rollouts; None = demonstrations only.
        dagger_episodes: rollouts per task of that round.
        dagger_gripper_label: where that round's gripper labels come from
            (`PipelineConfig.dagger_gripper_label`).
        init_from: fine-tune: training starts from the final policy of this arm's run
            (`TrainConfig.init_from`) instead of from scratch; None = from scratch.
        control: the arm this one is also paired with, the one that differs from it only in
            the lever (for arms built on another arm rather than on the recipe); None = none.
    """

    about: str
    train: dict[str, Any] = field(default_factory=dict)
    rollout: dict[str, Any] = field(default_factory=dict)
    episodes_per_task: int | None = None
    codec: str | None = None
    action_noise: float | None = None
    noise_tasks: tuple[str, ...] | None = None
    early_close: float | None = None
    grasp_settle: int | None = None
    curve_every: int = 0
    dagger_from: str | None = None
    dagger_episodes: int = 50
    dagger_gripper_label: str = "expert"
    init_from: str | None = None
    control: str | None = None

    def data(self, recipe: "Recipe") -> Demonstrations:
        """This arm's demonstrations: the recipe's with what the arm changes, over every task."""
        return Demonstrations(
            self.episodes_per_task or recipe.episodes_per_task,
            self.codec or recipe.codec,
            recipe.action_noise if self.action_noise is None else self.action_noise,
            recipe.noise_tasks if self.noise_tasks is None else self.noise_tasks,
            recipe.early_close if self.early_close is None else self.early_close,
            recipe.grasp_settle if self.grasp_settle is None else self.grasp_settle,
        ).of_tasks(TASK_NAMES)

    def trained_on(self, recipe: "Recipe") -> tuple[Any, ...]:
        """What this arm's policy is trained on and from: its demonstrations, DAgger round and
        starting policy."""
        dagger = (
            None
            if self.dagger_from is None
            else (self.dagger_from, self.dagger_episodes, self.dagger_gripper_label)
        )
        return (self.data(recipe), dagger, self.init_from)

    def builds_on(self) -> tuple[str, ...]:
        """The arms whose trained runs this arm's training needs (drives its rollouts or
        initialises it)."""
        return tuple(a for a in (self.dagger_from, self.init_from) if a is not None)


BASELINE_ARM = "recipe"
FINETUNE = {"steps": 2500, "lr": 1e-4, "warmup_steps": 100}
"""The fine-tuning of the arms that start from a trained policy: about one pass over 50
demonstrations and 50 rollouts per task, at a third of the recipe's learning rate."""
RECEDING_8 = {"temporal_ensemble": None, "execute_steps": 8}
"""Receding-horizon execution of 8 of each 16-step chunk, the recipe's before temporal
ensembling won."""
CLOSE_HOLD = 10
"""Control steps of the blocking-close arms: as long as the expert's grasping stage, in which
the demonstrations' arm stands still while the jaw closes."""
ARMS = {
    BASELINE_ARM: Arm("the current recipe, unchanged", curve_every=2500),
    "recipe_v4": Arm(
        "the recipe before issue 11's winner became the default: no EMA, absolute actions, no "
        "previous action, noise temperature 1, receding-horizon execution of 8 of 16 steps",
        train={
            "ema_decay": 0.0,
            "policy_overrides": {
                "delta_actions": False,
                "previous_action": False,
                "noise_temperature": 1.0,
            },
        },
        rollout=RECEDING_8,
    ),
    "h264": Arm("training frames stored as h264 (the old default), not losslessly", codec="h264"),
    "random_shift": Arm(
        "random-shift augmentation on every view (pad 4 px, random 64 px crop), training only",
        train={"policy_overrides": {"random_shift": 4}},
    ),
    "tactile_shift_24": Arm(
        "the tactile view shifted at random by up to 24 rows along the finger in training: the "
        "demonstrations grasp every wire at one height, so its imprint sits on the same rows, "
        "which a policy's own grasps move by up to 28",
        train={"policy_overrides": {"tactile_shift": 24}},
    ),
    "close_hold_10": Arm(
        "a blocking close in execution: when the gripper command turns to closed, the arm holds "
        "that step's joint targets for 10 control steps, the expert's grasping stage, as the "
        "demonstrations do (`CloseHold`); the same policy",
        rollout={"close_hold": CLOSE_HOLD},
    ),
    "tactile_shift_24_close_hold_10": Arm(
        "tactile_shift_24's policy executed with close_hold_10's blocking close",
        train={"policy_overrides": {"tactile_shift": 24}},
        rollout={"close_hold": CLOSE_HOLD},
        control="tactile_shift_24",
    ),
    "receding_8": Arm(
        "receding-horizon execution, 8 of each 16-step chunk, instead of temporal ensembling",
        rollout=RECEDING_8,
    ),
    "ensemble_newer": Arm(
        "temporal ensembling with m = -0.1 instead of ACT's 0.01: the newest chunk weighs 4.5x "
        "the oldest instead of 0.86x (a move's first chunks aim where targets usually are, "
        "results/aim_probe.json)",
        rollout={"temporal_ensemble": -0.1},
    ),
    "query_every_4": Arm(
        "temporal ensembling with the policy queried every 4 steps instead of every step "
        "(a quarter of the policy calls)",
        rollout={"execute_steps": 4},
    ),
    "noise_0": Arm(
        "deterministic sampling: the recipe's policy starts its flow from zero noise "
        "(noise temperature 0) instead of noise of half the standard deviation",
        rollout={"noise_temperature": 0.0},
    ),
    "noise_1": Arm(
        "the recipe's policy starts its flow from a standard normal draw (noise temperature "
        "1, pi0's) instead of half of one",
        rollout={"noise_temperature": 1.0},
    ),
    "flow_samples_1": Arm(
        "one noise and time draw per observation in the flow-matching loss (pi0's) instead of 4",
        train={"policy_overrides": {"flow_samples": 1}},
    ),
    "no_ema": Arm(
        "the last weights exported instead of their moving average (decay 0.999)",
        train={"ema_decay": 0.0},
    ),
    "absolute_actions": Arm(
        "joint targets generated as absolute angles instead of relative to the current ones",
        train={"policy_overrides": {"delta_actions": False}},
    ),
    "no_previous_action": Arm(
        "no observation history: the state without the previously executed action",
        train={"policy_overrides": {"previous_action": False}},
    ),
    "tokens_8x8": Arm(
        "8x8 = 64 tokens per 64 px view instead of 4x4 (about half the training speed)",
        train={"policy_overrides": {"token_grid": 8}},
    ),
    "keypoints_32": Arm(
        "32 spatial-softmax keypoints per view (the conv stem's 8x8 middle map) as one more "
        "token per view: where features are, finer than a token's 16 px (+1 % per training "
        "step, results/model_speed_train_options.json)",
        train={"policy_overrides": {"keypoints": 32}},
    ),
    "steps_20k": Arm(
        "20,000 training steps instead of 10,000", train={"steps": 20_000}, curve_every=10_000
    ),
    "demos_100": Arm("100 demonstrations per task instead of 50", episodes_per_task=100),
    "demos_200": Arm("200 demonstrations per task instead of 50", episodes_per_task=200),
    "demos_200_steps_20k": Arm(
        "200 demonstrations per task trained 20,000 steps instead of 50 trained 10,000 (about "
        "7 passes over ~91,000 frames at batch 32 instead of 3.5 for demos_200)",
        episodes_per_task=200,
        train={"steps": 20_000},
        curve_every=10_000,
        control="demos_200",
    ),
    "demos_200_steps_20k_gripper_newest": Arm(
        "demos_200_steps_20k's policy with its gripper command executed from the newest chunk, "
        "the joints still ensembled (missed grasps closed 15-32 mm above the grasp point)",
        episodes_per_task=200,
        train={"steps": 20_000},
        rollout={"gripper_newest": True},
        control="demos_200_steps_20k",
    ),
    "demos_200_steps_20k_noise_1": Arm(
        "demos_200_steps_20k's policy sampled from noise of temperature 1 (pi0's) instead of "
        "0.5 (its failed valve episodes sat still beside the button for 120 steps)",
        episodes_per_task=200,
        train={"steps": 20_000},
        rollout={"noise_temperature": 1.0},
        control="demos_200_steps_20k",
    ),
    "settle_5": Arm(
        "demonstrations whose expert stands still 5 control steps (1/3 s) at each grasp pose, "
        "the gripper open, before it closes, so that a close is shown with the arm at rest "
        "there (the policies' missed grasps closed 9-32 mm above the grasp point)",
        grasp_settle=5,
    ),
    "demos_200_settle_5": Arm(
        "settle_5's demonstrations, 200 per task",
        episodes_per_task=200,
        grasp_settle=5,
        control="demos_200",
    ),
    "chunk_32": Arm(
        "32-step action chunks instead of 16 (each ensembled prediction looks twice as far)",
        train={"horizon": 32},
    ),
    "no_dart": Arm(
        "clean demonstrations on every task, the recipe's until per-task DART (the arm "
        "dart_0.05_battery_valve of results/competence_privileged_v17 and competence_router_v18) "
        "became the default",
        action_noise=0.0,
    ),
    "dart_0.05": Arm(
        "the recipe's DART noise, N(0, 0.05^2) on the executed joint targets, on the wire's "
        "demonstrations too (on the ceiling it lost 20 points there)",
        noise_tasks=TASK_NAMES,
    ),
    "recovery_0.5": Arm(
        "recovery demonstrations, clean otherwise (one perturbation per collection): before "
        "half of the objects' first grasps the gripper closes 6-10 cm above the object and the "
        "arm stands still 1 s (`selvla.sim.EarlyClose`), the recovering expert labelling every "
        "step: open, go down, grasp",
        action_noise=0.0,
        early_close=0.5,
    ),
    "recovery_1.0": Arm(
        "recovery_0.5 with an early close before every object's first grasp",
        action_noise=0.0,
        early_close=1.0,
    ),
    "dagger_100": Arm(
        "one DAgger round on demos_100: 50 rollouts per task of demos_100's policy, every state "
        "labelled by the recovering expert, added to its 100 demonstrations (trained afresh)",
        episodes_per_task=100,
        dagger_from="demos_100",
        control="demos_100",
    ),
    "finetune_2500": Arm(
        "the recipe's policy trained 2,500 steps more on its own demonstrations (lr 1e-4): the "
        "control of dagger_finetune",
        train=FINETUNE,
        init_from=BASELINE_ARM,
    ),
    "dagger_finetune": Arm(
        "one DAgger round on the recipe: 50 rollouts per task of its policy, every state "
        "labelled by the recovering expert, added to its 50 demonstrations; its policy trained "
        "2,500 steps more on them (lr 1e-4)",
        train=FINETUNE,
        dagger_from=BASELINE_ARM,
        init_from=BASELINE_ARM,
        control="finetune_2500",
    ),
    "dagger_finetune_10": Arm(
        "dagger_finetune with 10 rollouts per task instead of 50 (a fifth of the rollout "
        "frames): does the harm scale with the rollouts' share of the data?",
        train=FINETUNE,
        dagger_from=BASELINE_ARM,
        dagger_episodes=10,
        init_from=BASELINE_ARM,
        control="finetune_2500",
    ),
    "dagger_finetune_10_arm": Arm(
        "dagger_finetune_10 with the expert labelling the arm only: each rollout frame's "
        "gripper label is the gripper command the policy executed there",
        train=FINETUNE,
        dagger_from=BASELINE_ARM,
        dagger_episodes=10,
        dagger_gripper_label="executed",
        init_from=BASELINE_ARM,
        control="finetune_2500",
    ),
    "dagger_finetune_2": Arm(
        "a second DAgger round: 50 rollouts per task of dagger_finetune's policy, labelled by "
        "the recovering expert, added to the data that policy trained on (the demonstrations "
        "and the first round's rollouts); its policy trained 2,500 steps more on them",
        train=FINETUNE,
        dagger_from="dagger_finetune",
        init_from="dagger_finetune",
        control="dagger_finetune",
    ),
}
"""The levers, each one thing changed from the recipe, except `recipe_v4`, the recipe before
issue 11's winner became the default (five levers undone at once: EMA, delta actions, previous
action, temperature and execution, to measure what they give together again), and the DAgger
arms, a round on top of another arm,
paired with their `control` as well as with the recipe: `dagger_100` trains afresh on
`demos_100`'s data and rollouts (two 10k-step trainings in a row, ~3.5 h here), and
`dagger_finetune` fine-tunes the recipe's policy (~1 h after the recipe with receding-horizon
rollouts; ensembled ones query the policy every step), beside
`finetune_2500`, the same fine-tuning without the rollouts. `dagger_finetune_2` is a second
round on top of `dagger_finetune` (~35 min after it), its rollouts aggregated with the first
round's; its control, `dagger_finetune`, lacks the round and its 2,500 steps of training."""


@dataclass(frozen=True)
class ArmSetup:
    """Where and how one arm runs: its pipeline and whose trained policy it evaluates."""

    name: str
    pipeline: Pipeline
    trains: bool
    earlier: Path | None = None
    """A `selvla eval` results file of this arm's run on its seeds, read instead of training
    and evaluating it here (`with_earlier_results`)."""


def arm_setups(
    root: Path,
    names: Sequence[str],
    recipe: Recipe,
    trials: int,
    tasks: tuple[str, ...],
    *,
    test: bool = False,
    collect_workers: int = 1,
    progress: bool = True,
) -> list[ArmSetup]:
    """The pipelines of arms `names`, on validation seeds under ROOT/arms/<arm>, or with
    `test` on the test seeds under ROOT/test/<arm> (evaluating the run validated before);
    `collect_workers` expert processes collect their datasets.

    Arms with the same data share ROOT/data/<episodes>_<codec>; an arm with the same data and
    training as an arm before it in `ARMS` evaluates that arm's run, whichever arms this call
    runs, so an arm's policy is the same in every invocation."""
    owners = _run_owners(recipe)
    setups = []
    for name in names:
        arm = ARMS[check_name("arm", name, ARMS)]
        data = arm.data(recipe).of_tasks(tasks)
        dagger_policy = (
            None
            if arm.dagger_from is None
            else root / "arms" / owners[arm.dagger_from] / "runs" / recipe.preset / POLICY_DIR
        )
        dagger_onto = None  # a later round aggregates: onto what its driver trained on
        if arm.dagger_from is not None and ARMS[arm.dagger_from].dagger_from is not None:
            dagger_onto = root / "arms" / owners[arm.dagger_from] / "dagger_data"
        train = _merged(recipe.train, arm.train)
        if arm.init_from is not None:
            train["init_from"] = str(root / "arms" / owners[arm.init_from] / "runs" / recipe.preset)
        config = PipelineConfig(
            root=root / ("test" if test else "arms") / name,
            tasks=tasks,
            episodes_per_task=data.episodes_per_task,
            image_size=recipe.image_size,
            presets=(recipe.preset,),
            train_overrides=train,
            trials=trials,
            execute_steps=arm.rollout.get("execute_steps", recipe.execute_steps),
            temporal_ensemble=arm.rollout.get("temporal_ensemble", recipe.temporal_ensemble),
            gripper_newest=arm.rollout.get("gripper_newest", False),
            close_hold=arm.rollout.get("close_hold", 0),
            noise_temperature=arm.rollout.get("noise_temperature"),
            eval_seed_start=EVAL_SEED_START if test else VALIDATION_SEED_START,
            codec=data.codec,
            action_noise=data.action_noise,
            noise_tasks=data.noise_tasks,
            early_close=data.early_close,
            grasp_settle=data.grasp_settle,
            data_dir=root / "data" / data.folder,
            runs_dir=root / "arms" / owners[name] / "runs",
            dagger_policy=dagger_policy,
            dagger_episodes=arm.dagger_episodes,
            dagger_gripper_label=arm.dagger_gripper_label,
            dagger_onto=dagger_onto,
            max_steps=recipe.max_steps,
            collect_workers=collect_workers,
            progress=progress,
        )
        trains = owners[name] == name and not test
        setups.append(ArmSetup(name, Pipeline(config), trains=trains))
    return setups


def _run_owners(recipe: Recipe) -> dict[str, str]:
    """Arm → the first arm in `ARMS` with the same data and training (whose run it uses)."""
    first_with: dict[str, str] = {}
    owners = {}
    for name, arm in ARMS.items():
        key = repr((arm.trained_on(recipe), sorted(_merged(recipe.train, arm.train).items())))
        owners[name] = first_with.setdefault(key, name)
    return owners


def _merged(base: dict[str, Any], change: dict[str, Any]) -> dict[str, Any]:
    """`base` with `change` applied; `policy_overrides` dicts are merged, not replaced."""
    merged = {**base, **change}
    if "policy_overrides" in base and "policy_overrides" in change:
        merged["policy_overrides"] = {**base["policy_overrides"], **change["policy_overrides"]}
    return merged


def run_arms(setups: list[ArmSetup]) -> dict[str, dict[str, Any]]:
    """Collect, train (arms that own their run) and evaluate every arm; {arm: {task: summary}}.

    Datasets are collected first, then runs trained (an arm built on others after the runs it
    needs, `Arm.builds_on`, however deep), then arms evaluated, so that an arm that
    evaluates another's run finds it trained when both are in `setups`. An arm built on one not
    in `setups` needs that arm trained before. An arm with earlier results
    (`with_earlier_results`) is neither trained nor evaluated: its results are read."""
    here = [s for s in setups if s.earlier is None]
    for setup in here:
        setup.pipeline.claim()
        setup.pipeline.collect()
    for setup in sorted(here, key=lambda s: _build_depth(s.name)):
        if setup.trains:
            setup.pipeline.dagger()
            setup.pipeline.train(setup.pipeline.config.presets[0])
    results = {}
    for setup in setups:
        pipeline, preset = setup.pipeline, setup.pipeline.config.presets[0]
        if setup.earlier is not None:
            tasks = earlier_results(setup.earlier, pipeline)["tasks"]
            results[setup.name] = {
                task: {k: v for k, v in tasks[task].items() if k != "episodes"}
                for task in pipeline.config.tasks
            }
            continue
        results[setup.name] = {
            task: pipeline.evaluate(preset, task)["result"] for task in pipeline.config.tasks
        }
    return results


def with_earlier_results(setups: list[ArmSetup], earlier: dict[str, Path]) -> list[ArmSetup]:
    """`setups` with the arms named in `earlier` read from those `selvla eval` results files of
    their runs (`selvla.study.earlier`) instead of trained and evaluated here. Refused for an
    arm not among `setups`, and for an arm whose run another arm here evaluates or builds on
    (that run is not here to use)."""
    by_name = _check_results_files(setups, earlier, "earlier")  # refuse a wrong file now
    runs = {by_name[name].pipeline.config.runs_dir for name in earlier}
    for s in setups:
        needs = [n for n in ARMS[s.name].builds_on() if n in earlier]
        shares = s.name not in earlier and s.pipeline.config.runs_dir in runs
        if needs or shares:
            raise InvalidValueError(
                f"arm {s.name!r} needs the run of {needs or 'an arm'} read from earlier results; "
                "run that arm here instead"
            )
    return [replace(s, earlier=earlier.get(s.name)) for s in setups]


def _build_depth(name: str) -> int:
    """0 for an arm trained on its own, else one more than the deepest arm it builds on."""
    return max((1 + _build_depth(other) for other in ARMS[name].builds_on()), default=0)


def curve_steps(setup: ArmSetup) -> list[int]:
    """The steps whose exported policies make the arm's success-vs-steps curve (the final
    policy's step last); empty for an arm without one (`Arm.curve_every`) or not trained here
    (its results read from earlier, or its run another arm's)."""
    every = ARMS[setup.name].curve_every
    if not every or not setup.trains or setup.earlier is not None:
        return []
    train = setup.pipeline.config.train_overrides
    exported, steps = train.get("export_every", 0), train["steps"]
    if exported and every % exported:
        raise InvalidValueError(
            f"arm {setup.name!r}: its curve every {every} steps needs policies exported at "
            f"those steps; export_every is {exported}"
        )
    return [*range(every, steps, every), steps] if exported else [steps]


def steps_curve(setup: ArmSetup) -> dict[str, dict[str, float]]:
    """{step: {task: average sub-task success, "average": over tasks}} on the arm's seeds, the
    intermediate policies evaluated here and the final one read from its evaluation."""
    pipeline, preset = setup.pipeline, setup.pipeline.config.presets[0]
    steps = curve_steps(setup)
    curve = {}
    for step in steps:
        exported = None if step == steps[-1] else step
        per_task = {
            task: pipeline.evaluate(preset, task, exported)["result"]["average"]
            for task in pipeline.config.tasks
        }
        curve[str(step)] = {**per_task, "average": sum(per_task.values()) / len(per_task)}
    return curve


def paired_vs_recipe(setups: list[ArmSetup]) -> dict[str, dict[str, Any]]:
    """Each arm's average sub-task success minus the recipe's, paired by seed, with a
    bootstrap 95% interval; empty when the recipe is not among `setups`."""
    return {
        name: delta
        for name, (_, delta) in _paired(setups, lambda name: BASELINE_ARM).items()
        if name != BASELINE_ARM
    }


def paired_vs_control(setups: list[ArmSetup]) -> dict[str, dict[str, Any]]:
    """{arm: {"control": its `Arm.control`, **the paired difference}} for the arms whose
    control is among `setups`."""
    return {
        name: {"control": control, **delta}
        for name, (control, delta) in _paired(setups, lambda name: ARMS[name].control).items()
    }


def check_before(setups: list[ArmSetup], before: dict[str, Path]) -> None:
    """Refuse, before any work, a `before` file that is not an earlier evaluation of its arm's
    run with the arm's config, seeds and execution (`earlier_results`), or names no arm here."""
    _check_results_files(setups, before, "before")


def _check_results_files(
    setups: list[ArmSetup], files: dict[str, Path], kind: str
) -> dict[str, ArmSetup]:
    """`setups` by name, once every file of `files` ({arm: a `selvla eval` results file}) is
    an evaluation of its arm's run here (`earlier_results`); `kind` names them in errors."""
    by_name = {s.name: s for s in setups}
    for name, path in files.items():
        if name not in by_name:
            raise InvalidValueError(
                f"{kind} results of {name!r}: not among the arms {list(by_name)}"
            )
        earlier_results(path, by_name[name].pipeline)
    return by_name


def paired_vs_before(setups: list[ArmSetup], before: dict[str, Path]) -> dict[str, Any]:
    """{arm: {"file", "tasks": {task: earlier average}, "average", "by_task": {task: paired
    difference}, **the paired difference}}: each arm named in `before` minus its own earlier
    evaluation (`selvla eval --task all` of its run, `check_before`), paired by seed, over all
    tasks and per task: what a change to the code between the two (the simulator, the data) did
    to the same arm."""
    by_name = {s.name: s for s in setups}
    out = {}
    for name, path in before.items():
        tasks = by_name[name].pipeline.config.tasks
        earlier = earlier_results(path, by_name[name].pipeline)["tasks"]
        averages = {task: float(earlier[task]["average"]) for task in tasks}
        now, then = _arm_scores(by_name[name]), eval_scores(dict.fromkeys(tasks, path))
        out[name] = {
            "file": str(path),
            "tasks": averages,
            "average": sum(averages.values()) / len(averages),
            "by_task": paired_by_task(now, then, tasks),
            **paired_difference(now, then),
        }
    return out


def _arm_scores(setup: ArmSetup) -> dict[str, float]:
    """ "task/seed" → the share of that trial's sub-tasks the arm did (here or read earlier)."""
    pipeline = setup.pipeline
    if setup.earlier is not None:
        return eval_scores(dict.fromkeys(pipeline.config.tasks, setup.earlier))
    return trial_scores(pipeline, pipeline.config.presets[0], pipeline.config.tasks)


def _paired(
    setups: list[ArmSetup], other: Callable[[str], str | None]
) -> dict[str, tuple[str, dict[str, Any]]]:
    """{arm: (other(arm), its paired difference from that arm)} where that arm is in `setups`."""
    by_name = {s.name: s for s in setups}
    pairs = {s.name: other(s.name) for s in setups}
    return {
        name: (base, paired_difference(_arm_scores(by_name[name]), _arm_scores(by_name[base])))
        for name, base in pairs.items()
        if base is not None and base in by_name
    }


def competence_payload(
    setups: list[ArmSetup],
    results: dict[str, dict[str, Any]],
    recipe: Recipe,
    seeds: str,
    reduced: bool,
    *,
    curves: bool = True,
    before: dict[str, Path] | None = None,
) -> dict[str, Any]:
    """`results/competence_ablation*.json`: each arm in `results/table1.json`'s layout
    (`presets.<arm>.tasks.<task>.average`, sub-tasks with intervals), the paired differences,
    what each arm changes, the seeds, and the stage times. `reduced`: a smaller budget than
    the recipe's (fewer steps, demonstrations, trials or tasks), said in every output.
    `curves`: evaluate the success-vs-steps curves (one evaluation per exported policy).
    `before`: arms paired with their own earlier evaluations (`paired_vs_before`)."""
    first = setups[0].pipeline.config
    return {
        "reduced": reduced,
        "recipe": recipe.describe(),
        "seeds": seeds,
        "trials_per_task": first.trials,
        "arms": {s.name: _describe_arm(ARMS[s.name], s) for s in setups},
        "presets": {name: preset_summary(per_task) for name, per_task in results.items()},
        "paired_vs_recipe": paired_vs_recipe(setups),
        "paired_vs_control": paired_vs_control(setups),
        "paired_vs_before": paired_vs_before(setups, before or {}),
        "steps_curve": {s.name: steps_curve(s) for s in setups if curves and curve_steps(s)[:-1]},
        "stage_seconds": {
            f"{s.name}/{stage}": seconds
            for s in setups
            for stage, seconds in s.pipeline.times().items()
        },
    }


def _describe_arm(arm: Arm, setup: ArmSetup) -> dict[str, Any]:
    return {
        "about": arm.about,
        "train": arm.train,
        "rollout": arm.rollout,
        "episodes_per_task": arm.episodes_per_task,
        "codec": arm.codec,
        "action_noise": arm.action_noise,
        **({} if arm.noise_tasks is None else {"noise_tasks": list(arm.noise_tasks)}),
        "early_close": arm.early_close,
        "grasp_settle": arm.grasp_settle,
        "dagger_from": arm.dagger_from,
        "init_from": arm.init_from,
        "trained_its_own_policy": setup.trains,
        **({"earlier_results": str(setup.earlier)} if setup.earlier is not None else {}),
        # The oracle rule its data's labels follow (None: collected before it was recorded).
        "label_rule": setup.pipeline.stage_result("collect").get("label_rule"),
    }


def competence_markdown(payload: dict[str, Any]) -> str:
    """The ablation table: per arm and task, average sub-task success; the paired Δ."""
    presets, paired = payload["presets"], payload["paired_vs_recipe"]
    tasks = list(next(iter(presets.values()))["tasks"])
    lines = ["# Competence ablation: one lever at a time against the current recipe", ""]
    if payload["reduced"]:
        lines += ["> **REDUCED budget: a planning run, not the ablation's protocol.**", ""]
    lines += [
        f"Closed loop on {payload['seeds']} ({payload['trials_per_task']} trials per task, the "
        f"same layouts for every arm). Recipe: `{payload['recipe']}`. Cells: average sub-task "
        "success; the task's all-sub-tasks rate (k/n) and Wilson 95% interval below it. Δ: "
        "average sub-task success minus the recipe's, in points, paired by seed, bootstrap "
        "95% interval.",
        "",
        "| arm | what it changes | " + " | ".join(tasks) + " | average | Δ vs recipe |",
        "|---|---|" + "---|" * (len(tasks) + 2),
    ]
    for name, summary in presets.items():
        cells = [
            f"{100 * summary['tasks'][t]['average']:.0f}%<br>"
            f"{format_rate(summary['tasks'][t]['task_success'], sep='<br>')}"
            for t in tasks
        ]
        delta = paired.get(name)
        shown = "—" if delta is None else _points(delta)
        about = payload["arms"][name]["about"]
        lines.append(
            f"| {name} | {about} | " + " | ".join(cells) + f" | {100 * summary['average']:.1f}%"
            f" | {shown} |"
        )
    lines.append("")
    lines += _failed_in_table(presets, tasks)
    lines += _grasps_table(presets, tasks)
    for name, delta in payload.get("paired_vs_control", {}).items():
        lines.append(
            f"- {name} minus its control {delta['control']}, paired by seed: "
            f"{_points(delta)} points."
        )
    for name, delta in payload.get("paired_vs_before", {}).items():
        per_task = "; ".join(f"{t} {_points(d)}" for t, d in delta["by_task"].items())
        lines.append(
            f"- {name} minus its earlier evaluation `{delta['file']}` ({100 * delta['average']:.1f}"
            f"%), paired by seed: {_points(delta)} points ({per_task})."
        )
    if payload.get("paired_vs_control") or payload.get("paired_vs_before"):
        lines.append("")
    for name, curve in payload.get("steps_curve", {}).items():
        best = max(curve, key=lambda step: curve[step]["average"])
        lines += [
            f"Success vs training steps ({name}, one run, its exported policies, the same seeds; "
            f"the best on these validation seeds: step {best}):",
            "",
            "| step | " + " | ".join(tasks) + " | average |",
            "|---|" + "---|" * (len(tasks) + 1),
        ]
        for step, row in curve.items():
            cells = [f"{100 * row[t]:.0f}%" for t in tasks]
            lines.append(f"| {step} | " + " | ".join(cells) + f" | {100 * row['average']:.1f}% |")
        lines.append("")
    return "\n".join(lines)


def _failed_in_table(presets: dict[str, Any], tasks: list[str]) -> list[str]:
    """Per arm and task, the phase each failed episode ended in; empty when no arm's results
    record `selvla.eval.report.failed_in`, "?" for an arm's made before it was."""
    return _per_task_table(
        "Where the failed episodes ended (the phase read from the world at their last step; "
        "failed: missed a sub-task):",
        presets,
        tasks,
        lambda task: (format_counts(task["failed_in"]) or "—") if "failed_in" in task else None,
    )


def _grasps_table(presets: dict[str, Any], tasks: list[str]) -> list[str]:
    """Per arm and task, the failed episodes that missed a grasp and the grasps missed
    (`selvla.eval.report.grasp_summary`); empty when no arm's results record it, "?" for an
    arm's made before it was."""
    return _per_task_table(
        "Why they failed: failed episodes with a grasp that closed on nothing, of all failed "
        "episodes (and grasps missed of grasps attempted):",
        presets,
        tasks,
        lambda task: (
            f"{task['grasps']['failed_with_a_miss']}/{task['grasps']['failed_episodes']} "
            f"({task['grasps']['missed']}/{task['grasps']['attempts']})"
            if task.get("grasps")
            else None
        ),
    )


def _per_task_table(
    caption: str,
    presets: dict[str, Any],
    tasks: list[str],
    cell: Callable[[dict[str, Any]], str | None],
) -> list[str]:
    """A Markdown table under `caption`: one row per arm, one `cell(task summary)` per task,
    "?" where the summary does not record it (None); empty if none does."""
    cells = {name: [cell(summary["tasks"][t]) for t in tasks] for name, summary in presets.items()}
    if all(c is None for row in cells.values() for c in row):
        return []
    lines = [caption, "", "| arm | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
    for name, row in cells.items():
        lines.append(f"| {name} | " + " | ".join("?" if c is None else c for c in row) + " |")
    return [*lines, ""]


def _points(delta: dict[str, Any]) -> str:
    low, high = (100 * x for x in delta["ci95"])
    return f"{100 * delta['mean']:+.1f} [{low:+.1f}, {high:+.1f}]"


def seed_range(trials: int, *, test: bool) -> str:
    """How the report names the seeds: validation or test, and the range."""
    start = EVAL_SEED_START if test else VALIDATION_SEED_START
    kind = "the test seeds" if test else "validation seeds"
    return f"{kind} {start}..{start + trials - 1} per task"


def check_tasks(tasks: Sequence[str] | None) -> tuple[str, ...]:
    return tuple(check_name("task", t, TASK_NAMES) for t in (tasks or TASK_NAMES))


FINAL_PRESETS = ("privileged", "privileged_router", "static_multimodal", "router_wrist_prompt")
"""The presets the final recipe is reported on: the skill ceilings (RGB's and the router's),
static fusion, the router."""


def final_payload(
    validation: dict[str, tuple[str, dict[str, Any], str]],
    test: dict[str, tuple[str, dict[str, Any], str]],
    evals: dict[str, Path] | None = None,
) -> dict[str, Any]:
    """`results/competence.json`: the final recipe's results per preset, joined from the
    ablations that measured it. `validation` / `test`: {preset: (results stem, that file's
    payload, the arm in it that is the final recipe)}, on validation and on test seeds. Each
    preset's summary keeps `results/table1.json`'s layout (`presets.<preset>.tasks.<task>`);
    `sources` says which file, arm, seeds and commit each came from. `evals`: {preset: its
    validation evaluation, a folder with `<task>/results.json` in it or one `selvla eval --task
    all` file (the `results/<name>_trials/<arm>.json` an ablation leaves)}; then `paired`
    holds every preset minus each later one in `FINAL_PRESETS`, paired by seed, with a
    bootstrap 95% interval."""
    for parts, seeds in ((validation, "validation seeds"), (test, "the test seeds")):
        for preset, (stem, payload, arm) in parts.items():
            _check_final_source(preset, stem, payload, arm, seeds)
    tasks = {
        preset: sorted(payload["presets"][arm]["tasks"])
        for parts in (validation, test)
        for preset, (_, payload, arm) in parts.items()
    }
    if len({tuple(t) for t in tasks.values()}) > 1:
        raise InvalidValueError(f"the final recipe's sources measured other tasks: {tasks}")

    def picked(parts: dict[str, tuple[str, dict[str, Any], str]]) -> dict[str, Any]:
        return {preset: payload["presets"][arm] for preset, (_, payload, arm) in parts.items()}

    def sources(parts: dict[str, tuple[str, dict[str, Any], str]]) -> dict[str, Any]:
        return {
            preset: {
                "results": f"results/{stem}.json",
                "arm": arm,
                "about": payload["arms"][arm]["about"],
                "seeds": payload["seeds"],
                "trials_per_task": payload["trials_per_task"],
                "commit": payload.get("_meta", {}).get("commit"),
            }
            for preset, (stem, payload, arm) in parts.items()
        }

    scores = {
        check_name("preset with a validation source", preset, validation): eval_scores(
            _results_files(Path(where), tasks[preset])
        )
        for preset, where in (evals or {}).items()
    }
    ordered = [preset for preset in FINAL_PRESETS if preset in scores]
    return {
        "presets": picked(validation),
        "test_presets": picked(test),
        "sources": {"validation": sources(validation), "test": sources(test)},
        "paired": {
            f"{a} minus {b}": paired_difference(scores[a], scores[b])
            for i, a in enumerate(ordered)
            for b in ordered[i + 1 :]
        },
    }


def _results_files(where: Path, tasks: Sequence[str]) -> dict[str, Path]:
    """{task: its `selvla eval` results file}: `where` itself for every task if it is a file,
    else `where/<task>/results.json`."""
    if where.is_file():
        return dict.fromkeys(tasks, where)
    return {task: where / task / "results.json" for task in tasks}


def _check_final_source(
    preset: str, stem: str, payload: dict[str, Any], arm: str, seeds: str
) -> None:
    """Refuse a source that is not `preset`'s full-protocol measurement on `seeds`."""
    check_name("preset", preset, FINAL_PRESETS)
    check_name(f"arm of results/{stem}.json", arm, payload["presets"])
    where = f"results/{stem}.json"
    if payload["recipe"]["preset"] != preset:
        raise InvalidValueError(f"{where} measured {payload['recipe']['preset']!r}, not {preset!r}")
    if not payload["seeds"].startswith(seeds):
        raise InvalidValueError(f"{where} was measured on {payload['seeds']}, not on {seeds}")
    if payload["reduced"]:
        raise InvalidValueError(f"{where} is a REDUCED planning run, not the protocol")


def final_markdown(payload: dict[str, Any]) -> str:
    """The final recipe per preset: validation seeds (what chose it), then the test seeds."""
    lines = ["# The final competence recipe per preset", ""]
    for key, seeds in (("presets", "validation"), ("test_presets", "test")):
        presets = payload[key]
        if not presets:
            continue
        tasks = list(next(iter(presets.values()))["tasks"])
        lines += [
            f"On {seeds} seeds. Cells: average sub-task success; the task's all-sub-tasks rate "
            "(k/n) and Wilson 95% interval below it.",
            "",
            "| preset | source | " + " | ".join(tasks) + " | average |",
            "|---|---|" + "---|" * (len(tasks) + 1),
        ]
        for preset, summary in presets.items():
            source = payload["sources"][seeds][preset]
            cells = [
                f"{100 * summary['tasks'][t]['average']:.0f}%<br>"
                f"{format_rate(summary['tasks'][t]['task_success'], sep='<br>')}"
                for t in tasks
            ]
            lines.append(
                f"| {preset} | {source['results']} `{source['arm']}` ({source['seeds']}, "
                f"{source['commit']}) | "
                + " | ".join(cells)
                + f" | {100 * summary['average']:.1f}% |"
            )
        lines.append("")
    for pair, delta in payload["paired"].items():
        lines.append(f"- {pair}, validation seeds, paired by seed: {_points(delta)} points.")
    return "\n".join(lines)
