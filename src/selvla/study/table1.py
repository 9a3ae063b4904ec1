"""Running the paper's Table I study in simulation: the budgets, the presets, and the order of
the stages.

Collects demonstrations of every task, trains every study preset (the five Table I columns, the
skill ceilings `privileged` and `privileged_router`, the sigmoid router, and the paper's router
without labels and on noisy labels) with the competence recipe, evaluates each on unseen seeds,
probes it open-loop on held-out demonstrations, and rewrites the report after every preset
(`selvla.study.report`). One resumable call: every stage leaves a marker under the root, so
calling again continues where it stopped; with a record (`PipelineConfig.record`, committed
beside the results) a study that needs more hours than a machine is lent for goes on from a
fresh root, after collecting the same demonstrations again. Anything below the full protocol
is a planning run, labelled REDUCED in every output.
"""

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from selvla.eval.offline import HELDOUT_SEED_START
from selvla.eval.rollout import EVAL_SEED_START
from selvla.sim import TASK_NAMES
from selvla.sim.tasks import label_rule, label_rule_id
from selvla.study.pipeline import HELDOUT_EPISODES, Pipeline, PipelineConfig
from selvla.study.report import BASELINE, paired_with, preset_summary, write_outputs
from selvla.train.config import TABLE1_POLICIES, train_config

FULL: dict[str, Any] = {
    "episodes": 50,
    "trials": 50,
    "steps": 10000,
    "batch_size": 32,
    "size": "cpu",
    "image_size": 64,
}
"""Budget (measured on this 2-core machine, one thread per process, two processes side by
side): collection ~2.5 s per episode (6 min), a `cpu`-size training step at batch 32 ~0.3 s
(10000 steps: 45-55 min per preset), an evaluation trial with a policy query every step 5-15 s
(150 trials: 15-30 min per preset): about 9 h of one core for the ten presets."""
REDUCED = {"episodes": 8, "trials": 5, "steps": 300}
LABELING_STUDY = ("router_wrist_prompt_no_labels", "router_wrist_prompt_noisy_labels")
"""The paper's router without routing labels and on noisy labels."""
RGB_CEILING = "privileged"
"""`rgb_only`'s views plus the task's hidden variable: what perfect perception of the decision
would give an RGB policy."""
CEILING = "privileged_router"
"""The skill ceiling that decides the study's validity: the paper's router (every view, its
labels) plus the hidden variable. The sensor policies read more than the decision from their
views (where a battery lies, when the jaw touches), so only a ceiling with their inputs bounds
them; against it a router's gap is what reading the hidden variable costs it (up to the
spread between two trainings)."""
STUDY_PRESETS = (
    *TABLE1_POLICIES,
    RGB_CEILING,
    CEILING,
    "router_wrist_prompt_sigmoid",
    *LABELING_STUDY,
)
"""Every preset of the study, in the order they are trained."""
VALID_CEILING = 0.8
"""The study answers the paper's question only where the ceiling reaches this average
sub-task success on every task: below it, manipulation, not perception, limits success."""


def is_planning_run(
    episodes: int,
    trials: int,
    steps: int,
    tasks: Sequence[str],
    model: dict[str, Any],
) -> bool:
    """Anything below the protocol, a subset of the tasks, or another model size, batch size
    or image size (`model`) is a planning run, not Table I."""
    return (
        episodes < FULL["episodes"]
        or trials < FULL["trials"]
        or steps < FULL["steps"]
        or set(tasks) != set(TASK_NAMES)
        or any(model[k] != FULL[k] for k in ("size", "batch_size", "image_size"))
    )


def run_table1(
    root: Path,
    *,
    reduced: bool = False,
    episodes: int | None = None,
    trials: int | None = None,
    steps: int | None = None,
    batch_size: int = FULL["batch_size"],
    size: str = FULL["size"],
    image_size: int = FULL["image_size"],
    presets: Sequence[str] = STUDY_PRESETS,
    tasks: Sequence[str] | None = None,
    num_envs: int = 1,
    record: Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the study under `root` and write its results; returns the payload of
    `results/table1.json`. `reduced` picks the REDUCED budget for counts left as None;
    `record` keeps each finished preset there and restores what it holds."""
    scale = REDUCED if reduced else FULL
    episodes = episodes or scale["episodes"]
    trials = trials or scale["trials"]
    steps = steps or scale["steps"]
    all_tasks = tuple(tasks or TASK_NAMES)
    model = {"size": size, "batch_size": batch_size, "image_size": image_size}
    planning = is_planning_run(episodes, trials, steps, all_tasks, model)
    config = PipelineConfig(
        root=Path(root),
        tasks=all_tasks,
        episodes_per_task=episodes,
        image_size=image_size,
        presets=tuple(presets),
        train_overrides=train_overrides(steps, batch_size, size),
        trials=trials,
        num_envs=num_envs,
        record_trials=1,
        record=record,
        progress=progress,
    )
    return run_stages(Pipeline(config), planning)


def train_overrides(steps: int, batch_size: int, size: str) -> dict[str, Any]:
    """What every preset trains with: at the full protocol the competence recipe's schedule
    (`selvla.study.competence.Recipe.train`, so the recipe's runs resume here as finished),
    scaled to a shorter run otherwise. Policies are exported at each quarter of the run."""
    return {
        "size": size,
        "steps": steps,
        "batch_size": batch_size,
        "warmup_steps": min(200, steps // 10),
        "checkpoint_every": max(1, min(500, steps // 4)),
        "export_every": max(1, steps // 4),
    }


def ceiling(presets: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The skill ceiling's average sub-task success per task, whether the study is valid
    (`VALID_CEILING` on every task), and per task the presets that did better than it (the
    ceiling is one trained policy: where another beats it, it bounds nothing); {} until the
    ceiling is evaluated."""
    if CEILING not in presets:
        return {}
    tasks = {t: s["average"] for t, s in presets[CEILING]["tasks"].items()}
    above = {
        task: [p for p, s in presets.items() if s["tasks"][task]["average"] > bar]
        for task, bar in tasks.items()
    }
    return {
        "preset": CEILING,
        "tasks": tasks,
        "average": presets[CEILING]["average"],
        "threshold": VALID_CEILING,
        "valid": all(a >= VALID_CEILING for a in tasks.values()),
        "exceeded_by": {task: names for task, names in above.items() if names},
    }


def run_stages(pipeline: Pipeline, planning: bool) -> dict[str, Any]:
    """Collect, restore what the record holds (once the demonstrations match it), label if a
    preset trains on noisy labels, then train, evaluate and probe each preset, recording it and
    rewriting the (partial) report after each one; returns the last report."""
    presets, tasks = pipeline.config.presets, pipeline.config.tasks
    pipeline.claim()
    pipeline.collect()
    pipeline.collect_heldout()
    restored = pipeline.restore()
    if pipeline.config.record is not None:
        record = Path(pipeline.config.record).resolve()
        print(f"record {record}: restored {', '.join(restored) or 'nothing'}", flush=True)
    if any(train_config(p).label_source == "noisy" for p in presets):
        pipeline.perturb_labels()
    payload: dict[str, Any] = {}
    for preset in presets:
        pipeline.train(preset)
        for task in tasks:
            pipeline.evaluate(preset, task)
        pipeline.offline(preset)
        pipeline.record_preset(preset)
        payload = root_payload(pipeline, planning)
        write_outputs(payload)
    return payload


def root_payload(pipeline: Pipeline, planning: bool) -> dict[str, Any]:
    """The report of every preset the root has finished (evaluated on every task and probed),
    whichever invocation ran it: invocations sharing a root each write the whole table so far.
    Study presets come first, in `STUDY_PRESETS` order."""
    tasks = pipeline.config.tasks
    names = dict.fromkeys((*STUDY_PRESETS, *pipeline.config.presets))
    finished = pipeline.stage_results()
    table: dict[str, dict[str, Any]] = {}
    offline: dict[str, dict[str, Any]] = {}
    for preset in names:
        evaluated = {t: finished.get(f"eval_{preset}_{t}", {}) for t in tasks}
        probed = finished.get(f"offline_{preset}", {})
        if probed and all(evaluated.values()):
            table[preset], offline[preset] = evaluated, probed
    complete = set(STUDY_PRESETS) <= set(table)
    return study_payload(pipeline, table, offline, planning, complete=complete)


def study_payload(
    pipeline: Pipeline,
    table: dict[str, dict[str, Any]],
    offline: dict[str, dict[str, Any]],
    planning: bool,
    complete: bool,
) -> dict[str, Any]:
    """What `results/table1.json` holds: the protocol, every preset's summary, the open-loop
    probe, the paired differences and the stage times."""
    config = pipeline.config
    presets = {p: preset_summary(t) for p, t in table.items()}
    return {
        "reduced": planning,
        "complete": complete,
        "note": (
            "REDUCED planning run: fewer demonstrations, trials and training steps than the "
            "paper's protocol; not a reproduction of Table I."
            if planning
            else "Full protocol: 50 demonstrations per task, >= 50 trials per task."
        ),
        "protocol": {
            "episodes_per_task": config.episodes_per_task,
            "trials_per_task": config.trials,
            "train": config.train_overrides,
            "image_size": config.image_size,
            "codec": config.codec,
            "action_noise": config.action_noise,
            "noise_tasks": None if config.noise_tasks is None else list(config.noise_tasks),
            "execute_steps": config.execute_steps,
            "temporal_ensemble": config.temporal_ensemble,
            "training_seeds": "0.. per task (collection, failed expert seeds skipped)",
            "eval_seeds": f"{EVAL_SEED_START}..{EVAL_SEED_START + config.trials - 1} per task",
            "heldout_seeds": f"{HELDOUT_SEED_START}.. per task, {HELDOUT_EPISODES} demonstrations",
            "label_rule": {
                "id": label_rule_id(config.tasks),
                "data": pipeline.stage_result("collect").get("label_rule"),
                "rule": label_rule(config.tasks),
            },
        },
        "presets": presets,
        "ceiling": ceiling(presets),
        "offline": offline,
        "paired_vs_static": paired_with(pipeline, list(table), config.tasks, BASELINE),
        "paired_vs_ceiling": paired_with(pipeline, list(table), config.tasks, CEILING),
        "stage_seconds": pipeline.times(),
        "training_seconds_all_calls": training_seconds(pipeline),
        "stage_commits": pipeline.commits(),
        "wall_clock_seconds": pipeline.wall_clock()["seconds"],
    }


def training_seconds(pipeline: Pipeline) -> dict[str, float | None]:
    """{train stage: wall seconds over every call that trained it}. A stage's own seconds count
    only the call that finished it; None where a resumed checkpoint did not count the earlier
    calls (or the stage ran before they were recorded)."""
    return {
        name: result.get("total_seconds")
        for name, result in pipeline.stage_results().items()
        if name.startswith("train_")
    }
