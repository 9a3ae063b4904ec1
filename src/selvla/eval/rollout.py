"""Closed-loop rollouts of a policy in vectorised sim envs, with ACT's temporal ensembling
(the default) or receding-horizon execution.

Owns the loop: reset envs with evaluation seeds, batch observations into the loader's batch
contract, ask the policy for a chunk, execute its first `execute_steps` actions (or the
ensembled prediction for each step), log router weights against the oracle camera labels of
`info`, collect sub-task success when a trial ends. Knows the policy only as an
`InferencePolicy`, and the sim only through `make_env`.
"""

import functools
import math
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv
from tqdm.auto import tqdm

from selvla.core.constants import (
    ACTION_DIM,
    ENV_OBS_AGENT_POS,
    ENV_OBS_PIXELS,
    GRASP_OFFSET,
    GRIPPER,
    GRIPPER_THRESHOLD,
    INFO_GRASP_OFFSET,
    INFO_GRIPPER_CLOSED,
    INFO_GRIPPING,
    INFO_ORACLE_CAMERAS,
    INFO_PHASE_INDEX,
    INFO_PLACES,
    INFO_PRIVILEGED_SIGNAL,
    INFO_PROGRESS,
    INFO_SUBTASK_SUCCESS,
    INFO_TASK,
    INFO_WORLD_ORACLE_CAMERAS,
    INFO_WORLD_PHASE_INDEX,
    OBS_PREVIOUS_ACTION,
    OBS_PRIVILEGED,
    OBS_STATE,
    ROUTED_VIEWS,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.errors import InvalidValueError
from selvla.core.inference import InferencePolicy
from selvla.eval.faults import ENV_OBS_SENSOR_PRESENT, parse_fault, with_faults
from selvla.eval.watchdog import (
    SensorWatchdog,
    WatchdogConfig,
    check_watchdog_on,
    parse_frozen_after,
)

EVAL_SEED_START = 100_000
"""Evaluation (test) seeds start here; `selvla collect` seeds start at 0, so the two never meet.
A study reports on them; nothing is tuned on them."""

VALIDATION_SEED_START = 300_000
"""Validation seeds: recipes, levers and checkpoints are chosen on these, never on the test
seeds (100000..) nor on the held-out demonstrations of the open-loop probe (200000..)."""

TEMPORAL_ENSEMBLE = 0.01
EXECUTE_STEPS = 1
"""The default execution: ACT's temporal ensembling with its coefficient m, the policy
queried every `EXECUTE_STEPS` steps, i.e. every step (`TemporalEnsemble`). Chosen on
validation seeds over receding-horizon execution of 8 of 16 steps: +5.6 points [-4.2, +15.6]
of average sub-task success on the routed policy and +15.3 [+1.7, +28.9] on the privileged
ceiling, at twice the evaluation time (`selvla bench
competence`, results/competence_v4.json, competence_privileged_v4.json)."""


class ChunkExecutor(Protocol):
    """Turns the chunks predicted during one trial into the action of each control step."""

    def due(self, step: int) -> bool:
        """Whether the policy must be queried before control step `step` (0-based)."""
        ...

    def add(self, step: int, chunk: np.ndarray) -> None:
        """Keep `chunk` [H, A], predicted from the observation before step `step`."""
        ...

    def action(self, step: int) -> np.ndarray:
        """The action [A] to execute at step `step`."""
        ...


@dataclass
class RecedingHorizon:
    """Execute the first `execute_steps` actions of each chunk, then query again."""

    execute_steps: int
    queue: deque[np.ndarray] = field(default_factory=deque)

    def due(self, step: int) -> bool:
        return not self.queue

    def add(self, step: int, chunk: np.ndarray) -> None:
        self.queue.extend(chunk[: self.execute_steps])

    def action(self, step: int) -> np.ndarray:
        return self.queue.popleft()


@dataclass
class TemporalEnsemble:
    """ACT's temporal ensembling (Zhao et al. 2023, Algorithm 2).

    Every chunk predicted so far that covers step t (queried at step s ≤ t < s + H) predicts
    a_t as chunk[t - s]. Ordered oldest first, i = 0, 1, ..., the executed action is

        a_t = Σ_i w_i · a_t^(i) / Σ_i w_i,   w_i = exp(−m · i),

    so w_0 is the weight of the OLDEST prediction, as in the paper ("w_0 is the weight for the
    oldest action") and ACT's code. m > 0 weighs older predictions more (ACT: 0.01; a smaller
    m takes in new observations faster), m = 0 is the plain mean, m < 0 weighs newer ones more.
    A very large m executes the oldest prediction that still covers the step (queried up to
    H - 1 steps earlier). The gripper dimension is averaged like the joints; the env thresholds
    its command at 0.5 (a binary gripper): for 0/1 commands, a weighted majority.

    The policy is queried every `every` steps (ACT: every step) and whenever no kept chunk
    covers the step. Weights are computed from shifted exponents, so no m overflows.

    `newest`: action dimensions executed from the newest chunk that covers the step instead of
    the ensemble (`RolloutConfig.gripper_newest`: the gripper, so that a close follows the
    latest observation of where the fingers are, not a majority of older predictions).
    """

    coefficient: float
    every: int = 1
    newest: tuple[int, ...] = ()
    chunks: deque[tuple[int, np.ndarray]] = field(default_factory=deque)
    last_query: int | None = None

    def due(self, step: int) -> bool:
        if self.last_query is None or step - self.last_query >= self.every:
            return True
        # The newest chunk ends last: if it does not reach this step, none does.
        start, chunk = self.chunks[-1]
        return start + len(chunk) <= step

    def add(self, step: int, chunk: np.ndarray) -> None:
        self.chunks.append((step, chunk))
        self.last_query = step

    def action(self, step: int) -> np.ndarray:
        self._drop_expired(step)
        predictions = np.stack([chunk[step - start] for start, chunk in self.chunks])
        exponents = -self.coefficient * np.arange(len(predictions), dtype=np.float64)
        weights = np.exp(exponents - exponents.max())
        action = (weights @ predictions.astype(np.float64) / weights.sum()).astype(np.float32)
        if self.newest:  # every env step: nothing to copy in the default execution
            action[list(self.newest)] = predictions[-1, list(self.newest)]
        return action

    def _drop_expired(self, step: int) -> None:
        # Chunks are kept in query order and have one length, so they expire oldest first.
        while self.chunks and self.chunks[0][0] + len(self.chunks[0][1]) <= step:
            self.chunks.popleft()


@dataclass
class CloseHold:
    """A blocking close: when the executed gripper command turns from open to closed, the arm
    keeps that step's joint targets, the gripper closed, for `steps` control steps, as a robot's
    grasp primitive waits for its jaw; then `inner`'s actions resume. The chunks predicted
    meanwhile are kept and ensembled as usual, only not executed. The demonstrations hold the
    arm still while the jaw closes (the expert's grasping stage); a policy's arm drifts, and a
    wire on its rails ratchets along the finger as it does (`selvla.eval.imprint`)."""

    inner: ChunkExecutor
    steps: int
    held: np.ndarray | None = None
    left: int = 0
    closed: bool = False

    def due(self, step: int) -> bool:
        return self.inner.due(step)

    def add(self, step: int, chunk: np.ndarray) -> None:
        self.inner.add(step, chunk)

    def action(self, step: int) -> np.ndarray:
        action = self.inner.action(step)
        if self.left > 0 and self.held is not None:
            self.left -= 1
            return self.held.copy()
        closing = bool(action[GRIPPER] >= GRIPPER_THRESHOLD)
        if closing and not self.closed:
            self.held, self.left = action.copy(), self.steps - 1
        self.closed = closing
        return action


@dataclass(frozen=True)
class RolloutConfig:
    """How to roll out one task.

    Attributes:
        trials: episodes per task, seeds `seed_start .. seed_start + trials - 1`.
        seed_start: first evaluation seed (≥ EVAL_SEED_START keeps eval off training seeds).
        num_envs: parallel envs; 1 runs in-process (SyncVectorEnv), more in subprocesses.
        execute_steps: with `temporal_ensemble`, the policy is queried every this many steps
            (1 = every step, as ACT does); without, the actions of each predicted chunk
            executed before replanning.
        max_steps: episode cap in control steps; None = the task's own `max_steps`.
        image_size: side of the rendered images; must match the training data.
        views: the views rendered and handed to the policy.
        record_trials: the first this many trials keep every frame for videos.
        timeline_trials: the first this many trials are plotted (every trial logs its router
            weights, oracle labels and phase per step).
        temporal_ensemble: ACT's temporal ensembling coefficient m (Zhao et al. 2023, 0.01
            there and here by default), any finite value; None = off (receding horizon). See
            `TemporalEnsemble`.
        faults: sensor faults injected into every trial, as `VIEW:KIND[@SECONDS]` strings
            (`selvla.eval.faults`); each view must be one of `views`.
        watchdog: run the sensor watchdog (`selvla.eval.watchdog`) on every batch before the
            policy sees it: black, saturated or frozen views are masked as missing.
        frozen_after: with `watchdog`, per-view counts of repeated frames that make a view
            frozen, as `VIEW=N` strings (`selvla.eval.watchdog.parse_frozen_after`); a view
            not named is frozen at its first repeat.
        gripper_newest: with `temporal_ensemble`, execute the gripper command from the newest
            chunk and ensemble only the joints (`TemporalEnsemble.newest`).
        close_hold: control steps of a blocking close (`CloseHold`); 0 = none.
    """

    trials: int = 50
    seed_start: int = EVAL_SEED_START
    num_envs: int = 1
    execute_steps: int = EXECUTE_STEPS
    max_steps: int | None = None
    image_size: int = 64
    views: tuple[str, ...] = ("wrist", "external", "thermal", "tactile")
    record_trials: int = 2
    timeline_trials: int = 4
    temporal_ensemble: float | None = TEMPORAL_ENSEMBLE
    faults: tuple[str, ...] = ()
    watchdog: bool = False
    frozen_after: tuple[str, ...] = ()
    gripper_newest: bool = False
    close_hold: int = 0

    def __post_init__(self) -> None:
        for name in ("trials", "num_envs", "execute_steps", "image_size"):
            if getattr(self, name) < 1:
                raise InvalidValueError(f"rollout {name}={getattr(self, name)}: expected >= 1")
        check_close_hold(self.close_hold)
        if self.seed_start < 0 or (self.max_steps is not None and self.max_steps < 1):
            raise InvalidValueError("rollout seed_start must be >= 0 and max_steps >= 1")
        check_coefficient(self.temporal_ensemble)
        if self.gripper_newest and self.temporal_ensemble is None:
            raise InvalidValueError(
                "gripper_newest needs temporal ensembling: receding-horizon execution already "
                "executes every dimension from the newest chunk"
            )
        for fault in map(parse_fault, self.faults):
            if fault.view not in self.views:
                raise InvalidValueError(f"fault {fault}: the policy reads only {self.views}")
        self.watchdog_config()

    def watchdog_config(self) -> WatchdogConfig:
        """The sensor watchdog's thresholds: the defaults with `frozen_after`'s counts."""
        check_watchdog_on(self.frozen_after, self.watchdog)
        return WatchdogConfig(view_frozen_after=parse_frozen_after(self.frozen_after, self.views))

    def chunk_executor(self) -> ChunkExecutor:
        """A fresh executor for one trial, as this config chooses."""
        return chunk_executor(
            self.execute_steps, self.temporal_ensemble, self.gripper_newest, self.close_hold
        )


def check_coefficient(m: float | None) -> None:
    """Refuse a temporal-ensembling coefficient that is neither None nor a finite number."""
    finite = isinstance(m, int | float) and not isinstance(m, bool) and math.isfinite(m)
    if m is not None and not finite:
        raise InvalidValueError(
            f"temporal_ensemble={m!r}: expected a finite coefficient m (ACT uses 0.01; 0 "
            "weighs every chunk alike) or None for receding-horizon execution"
        )


def check_close_hold(steps: int) -> None:
    """Refuse a blocking close that is not a whole number of control steps ≥ 0."""
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise InvalidValueError(
            f"close_hold={steps!r}: expected a whole number of control steps >= 0 (0 = none)"
        )


def chunk_executor(
    execute_steps: int,
    temporal_ensemble: float | None,
    gripper_newest: bool = False,
    close_hold: int = 0,
) -> ChunkExecutor:
    """A fresh executor for one episode: `TemporalEnsemble(temporal_ensemble)` querying every
    `execute_steps` steps (the gripper from the newest chunk with `gripper_newest`), or with
    `temporal_ensemble` None `RecedingHorizon(execute_steps)`; inside a `CloseHold` of
    `close_hold` steps if that is > 0."""
    check_close_hold(close_hold)
    executor: ChunkExecutor
    if temporal_ensemble is None:
        executor = RecedingHorizon(execute_steps)
    else:
        newest = (GRIPPER,) if gripper_newest else ()
        executor = TemporalEnsemble(temporal_ensemble, execute_steps, newest)
    return CloseHold(executor, close_hold) if close_hold else executor


@dataclass
class TrialResult:
    """What one trial produced. Arrays are per control step."""

    seed: int
    subtask_success: dict[str, bool]
    steps: int
    weights: np.ndarray  # [T, V-1] router weights (NaN without a router)
    oracle: np.ndarray  # [T, V-1]
    phase: np.ndarray  # [T]
    frames: list[dict[str, np.ndarray]] = field(default_factory=list)
    watchdog_flags: dict[str, int] = field(default_factory=dict)
    """Per view, how many of the trial's policy queries the sensor watchdog masked it in."""
    gripper_closed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """bool[T]: the step's gripper command was closed; empty from an env that does not say."""
    gripping: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """bool[T]: after the step, both fingers touched an object the task grasps (same caveat)."""
    progress: dict[str, float] = field(default_factory=dict)
    """The task's progress measures (`INFO_PROGRESS`), each its maximum over the trial's steps;
    empty for a task without any or an env that does not report them."""
    grasp_offset: np.ndarray = field(default_factory=lambda: np.zeros((0, len(GRASP_OFFSET))))
    """float64[T, 4]: after the step, the tool against the nearest grasp of the task's plan
    (`INFO_GRASP_OFFSET`, entries `GRASP_OFFSET`); empty from an env that does not say."""
    places: dict[str, str] = field(default_factory=dict)
    """Where each pick-and-place sub-task's object ended (`INFO_PLACES` at the last step);
    empty for a task without any or an env that does not say."""


@dataclass
class _Trial:
    """The trial one env runs: the chunks it executes and what it has logged so far."""

    index: int
    seed: int
    filmed: bool
    executor: ChunkExecutor
    weights: np.ndarray | None = None
    """[V-1] router weights of the newest chunk; None without a router. Without ensembling that
    chunk is the one being executed; with it, the executed action blends several chunks, and
    the newest one's weights are logged (they saw the latest observation)."""
    logged_weights: list[np.ndarray] = field(default_factory=list)
    logged_oracle: list[np.ndarray] = field(default_factory=list)
    logged_phase: list[int] = field(default_factory=list)
    logged_closed: list[bool] = field(default_factory=list)
    logged_gripping: list[bool] = field(default_factory=list)
    logged_grasp_offset: list[np.ndarray] = field(default_factory=list)
    progress: dict[str, float] = field(default_factory=dict)
    frames: list[dict[str, np.ndarray]] = field(default_factory=list)
    watchdog_flags: dict[str, int] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.logged_phase)

    @property
    def due(self) -> bool:
        """Whether the policy must be queried before this trial's next step."""
        return self.executor.due(self.steps)

    def plan(self, chunk: np.ndarray, weights: np.ndarray | None) -> None:
        """Hand the chunk [H, A] predicted for the next step, chosen with `weights`, to the
        executor."""
        self.executor.add(self.steps, chunk)
        self.weights = weights

    def next_action(self) -> np.ndarray:
        return self.executor.action(self.steps)

    def record(
        self, obs: dict[str, Any], info: dict[str, Any], row: int, views: Iterable[str]
    ) -> None:
        """Log the step that env `row` of the vector env has just taken."""
        # Every trial logs its router weights (they score the router's agreement); only the
        # first `timeline_trials` are plotted and the first `record_trials` filmed.
        weights = np.full(len(ROUTED_VIEWS), np.nan) if self.weights is None else self.weights
        self.logged_weights.append(np.asarray(weights, dtype=np.float32))
        # Scored against the phase read from the world (`INFO_WORLD_PHASE`): under a learned
        # policy the expert's stage machine moves on by timeout. An env without it (a fake, a
        # real cell) gives its own phase.
        oracle_key, phase_key = (
            (INFO_WORLD_ORACLE_CAMERAS, INFO_WORLD_PHASE_INDEX)
            if INFO_WORLD_ORACLE_CAMERAS in info
            else (INFO_ORACLE_CAMERAS, INFO_PHASE_INDEX)
        )
        self.logged_oracle.append(np.asarray(info[oracle_key][row], dtype=np.float32))
        self.logged_phase.append(int(info[phase_key][row]))
        if INFO_GRIPPING in info:
            self.logged_closed.append(bool(info[INFO_GRIPPER_CLOSED][row]))
            self.logged_gripping.append(bool(info[INFO_GRIPPING][row]))
        if INFO_GRASP_OFFSET in info:
            self.logged_grasp_offset.append(np.asarray(info[INFO_GRASP_OFFSET][row], np.float64))
        if INFO_PROGRESS in info:
            for name, value in _row(info, INFO_PROGRESS, row).items():
                self.progress[name] = max(float(value), self.progress.get(name, -np.inf))
        if self.filmed:
            self.frames.append({v: obs[ENV_OBS_PIXELS][v][row].copy() for v in views})

    def finish(self, info: dict[str, Any], row: int) -> TrialResult:
        """The result of the trial, whose last step `info` (row `row`) reports."""
        success = _row(info, INFO_SUBTASK_SUCCESS, row)
        places = _row(info, INFO_PLACES, row) if INFO_PLACES in info else {}
        return TrialResult(
            seed=self.seed,
            subtask_success={name: bool(ok) for name, ok in success.items()},
            steps=self.steps,
            weights=np.array(self.logged_weights, np.float32).reshape(-1, len(ROUTED_VIEWS)),
            oracle=np.array(self.logged_oracle, np.float32).reshape(-1, len(ROUTED_VIEWS)),
            phase=np.array(self.logged_phase, dtype=np.int64),
            frames=self.frames,
            watchdog_flags=dict(self.watchdog_flags),
            gripper_closed=np.array(self.logged_closed, dtype=bool),
            gripping=np.array(self.logged_gripping, dtype=bool),
            progress=dict(self.progress),
            grasp_offset=np.array(self.logged_grasp_offset, np.float64).reshape(
                -1, len(GRASP_OFFSET)
            ),
            places={name: str(where) for name, where in places.items()},
        )


def _row(info: dict[str, Any], key: str, row: int) -> Any:
    """Env `row`'s value of `info[key]`; the vector env stacks dict values key by key (with a
    `_key` mask beside each)."""
    value = info[key]
    if isinstance(value, dict):
        return {k: _row(value, k, row) for k in value if not k.startswith("_")}
    return value[row]


def obs_to_batch(
    obs: dict[str, Any],
    rows: list[int],
    prompts: list[str],
    views: tuple[str, ...],
    hidden: np.ndarray | None = None,
    previous: np.ndarray | None = None,
) -> dict[str, Any]:
    """Vector-env observations of envs `rows` → the data loader's batch contract.

    obs[ENV_OBS_PIXELS][view]: uint8 [E, S, S, 3], obs[ENV_OBS_AGENT_POS]: float32 [E, 7] →
    {image_key(v): uint8 [B, S, S, 3], image_mask_key(v): bool [B], OBS_STATE: float32 [B, 7],
    TASK: list[str] of length B}. The masks are True unless a fault wrapper reports a sensor
    missing (obs[ENV_OBS_SENSOR_PRESENT][view] = 0). With `hidden` (float [E], each env's hidden
    variable from its info, NaN where unknown) and every row's known, also OBS_PRIVILEGED:
    float32 [B, 1], which only a privileged policy reads; without it a privileged policy says
    the key is missing. With `previous` (float [E, 7], the action each env executed last, its
    state after a reset), also OBS_PREVIOUS_ACTION: float32 [B, 7].
    """
    batch: dict[str, Any] = {}
    present = obs.get(ENV_OBS_SENSOR_PRESENT, {})
    for view in views:
        pixels = obs[ENV_OBS_PIXELS][view][rows]
        batch[image_key(view)] = torch.from_numpy(np.ascontiguousarray(pixels))
        mask = np.asarray(present[view])[rows] != 0 if view in present else np.ones(len(rows))
        batch[image_mask_key(view)] = torch.from_numpy(np.asarray(mask, dtype=bool))
    batch[OBS_STATE] = torch.from_numpy(np.asarray(obs[ENV_OBS_AGENT_POS][rows], dtype=np.float32))
    batch[TASK] = [prompts[r] for r in rows]
    if hidden is not None and not np.isnan(hidden[rows]).any():
        batch[OBS_PRIVILEGED] = torch.from_numpy(hidden[rows].astype(np.float32)[:, None])
    if previous is not None:
        batch[OBS_PREVIOUS_ACTION] = torch.from_numpy(previous[rows].astype(np.float32))
    return batch


def make_vector_env(
    task: str, config: RolloutConfig, num_envs: int, make_env: Callable[..., gym.Env]
) -> SyncVectorEnv | AsyncVectorEnv:
    if config.faults:
        make_env = with_faults(make_env, tuple(map(parse_fault, config.faults)))
    factory = functools.partial(make_env, task, image_size=config.image_size, views=config.views)
    if num_envs == 1:
        return SyncVectorEnv([factory], autoreset_mode=AutoresetMode.DISABLED)
    # forkserver: a forked child would inherit the parent's EGL context and torch threads.
    return AsyncVectorEnv(
        [factory] * num_envs, autoreset_mode=AutoresetMode.DISABLED, context="forkserver"
    )


def _action_bounds(task: str, envs: gym.vector.VectorEnv) -> tuple[np.ndarray, np.ndarray]:
    space = envs.single_action_space
    if not isinstance(space, gym.spaces.Box):
        raise InvalidValueError(
            f"task {task!r} has action space {space}; expected a Box (joint targets)"
        )
    return space.low, space.high


class _VectorRollout:
    """One `rollout_task` in progress: the trial each env runs (None: idle, no trial left to
    start), the latest observations, prompts and hidden variables, and the results so far."""

    def __init__(
        self, envs: SyncVectorEnv | AsyncVectorEnv, config: RolloutConfig, cap: int, task: str
    ) -> None:
        self.envs, self.config, self.cap = envs, config, cap
        self.low, self.high = _action_bounds(task, envs)
        self.seeds = [config.seed_start + i for i in range(config.trials)]
        self.started_trials = 0
        self.trials: list[_Trial | None] = []
        self.results: dict[int, TrialResult] = {}
        self.obs: dict[str, Any] = {}
        self.prompts: list[str] = []
        self.hidden = np.full(envs.num_envs, np.nan, dtype=np.float32)
        """Each env's hidden variable as its latest info reports it (`INFO_PRIVILEGED_SIGNAL`,
        read at every step; NaN: not reported), for the privileged skill-ceiling policy only."""
        self.previous = np.zeros((envs.num_envs, ACTION_DIM), dtype=np.float32)
        """The action each env executed last (its state after a reset): OBS_PREVIOUS_ACTION."""
        self.watchdog = (
            SensorWatchdog(config.views, config.watchdog_config()) if config.watchdog else None
        )
        """One stream per trial (its index), so no history crosses from one trial to the next."""

    @property
    def running(self) -> bool:
        return any(trial is not None for trial in self.trials)

    def start(self, prompt: str) -> None:
        """Start the first trial in every env."""
        self.trials = [self._next_trial() for _ in range(self.envs.num_envs)]
        self.prompts = [prompt] * self.envs.num_envs
        seeds: list[int | None] = [None if t is None else t.seed for t in self.trials]
        self.obs, info = self.envs.reset(seed=seeds)
        self.previous = np.asarray(self.obs[ENV_OBS_AGENT_POS], dtype=np.float32).copy()
        self._read_prompts(info, range(self.envs.num_envs))
        self._read_hidden(info, range(self.envs.num_envs))

    def plan(self, policy: InferencePolicy) -> None:
        """Ask the policy for a chunk for every trial whose executor is due for one."""
        rows = [i for i, t in enumerate(self.trials) if t is not None and t.due]
        if not rows:
            return
        batch = obs_to_batch(
            self.obs, rows, self.prompts, self.config.views, self.hidden, self.previous
        )
        if self.watchdog is not None:
            self._watch(self.watchdog, batch, rows)
        actions, weights = policy.predict_action_chunk(batch)
        chunks = actions.detach().cpu().numpy().astype(np.float32)
        for j, i in enumerate(rows):
            trial = self.trials[i]
            assert trial is not None
            chosen = None if weights is None else weights[j].detach().cpu().numpy()
            trial.plan(chunks[j], chosen)

    def step(self) -> int:
        """Execute one queued action in every env, log it, finish the trials that ended and start
        the next ones. Returns how many trials finished."""
        self.previous = self._next_actions()
        self.obs, _, terminated, truncated, info = self.envs.step(self.previous)
        self._read_hidden(info, range(self.envs.num_envs))
        ended = np.logical_or(terminated, truncated)
        reset = np.zeros(len(self.trials), dtype=bool)
        seeds: list[int | None] = [None] * len(self.trials)
        finished = 0
        for i, trial in enumerate(self.trials):
            if trial is None:
                # An idle env still has to be reset when it ends: the vector env refuses to
                # step a finished env with autoreset disabled.
                reset[i] = bool(ended[i])
                continue
            trial.record(self.obs, info, i, self.config.views)
            if ended[i] or trial.steps >= self.cap:
                self.results[trial.index] = trial.finish(info, i)
                if self.watchdog is not None:
                    self.watchdog.forget(trial.index)
                finished += 1
                reset[i] = True
                following = self._next_trial()
                self.trials[i] = following
                seeds[i] = None if following is None else following.seed
        if reset.any():
            self.obs, reset_info = self.envs.reset(seed=seeds, options={"reset_mask": reset})
            self._read_prompts(reset_info, np.flatnonzero(reset))
            self.hidden[reset] = np.nan  # a new episode: only its own info may say
            self.previous[reset] = self.obs[ENV_OBS_AGENT_POS][reset]
            self._read_hidden(reset_info, np.flatnonzero(reset))
        return finished

    def _watch(self, watchdog: SensorWatchdog, batch: dict[str, Any], rows: list[int]) -> None:
        """Mask the views of `batch` (envs `rows`) that the watchdog flags; count them."""
        trials = [t for t in (self.trials[i] for i in rows) if t is not None]
        flags = watchdog.apply(batch, [t.index for t in trials])
        for trial, flagged in zip(trials, flags, strict=True):
            for view in flagged:
                trial.watchdog_flags[view] = trial.watchdog_flags.get(view, 0) + 1

    def ordered_results(self) -> list[TrialResult]:
        return [self.results[i] for i in range(self.config.trials)]

    def _next_trial(self) -> _Trial | None:
        if self.started_trials == self.config.trials:
            return None
        index = self.started_trials
        self.started_trials += 1
        filmed = index < self.config.record_trials
        executor = self.config.chunk_executor()
        return _Trial(index=index, seed=self.seeds[index], filmed=filmed, executor=executor)

    def _next_actions(self) -> np.ndarray:
        actions = np.stack(
            [
                trial.next_action()
                if trial is not None
                # An idle env holds still; its output is ignored.
                else np.asarray(self.obs[ENV_OBS_AGENT_POS][i], dtype=np.float32)
                for i, trial in enumerate(self.trials)
            ]
        )
        # A sampled chunk may leave the joint or gripper range slightly; the env rejects
        # out-of-range actions, a real robot driver would clamp them the same way.
        return np.clip(actions, self.low, self.high).astype(np.float32)

    def _read_prompts(self, info: dict[str, Any], rows: Iterable[int]) -> None:
        if INFO_TASK in info:
            for row in rows:
                self.prompts[row] = str(info[INFO_TASK][row])

    def _read_hidden(self, info: dict[str, Any], rows: Iterable[int]) -> None:
        if INFO_PRIVILEGED_SIGNAL not in info:
            return
        # The vector env marks which envs' infos carried the key (`_key`).
        present = info.get("_" + INFO_PRIVILEGED_SIGNAL)
        for row in rows:
            if present is None or present[row]:
                self.hidden[row] = float(info[INFO_PRIVILEGED_SIGNAL][row])


@torch.no_grad()
def rollout_task(
    policy: InferencePolicy,
    task: str,
    config: RolloutConfig,
    *,
    make_env: Callable[..., gym.Env],
    max_steps: int,
    prompt: str,
    progress: bool = True,
) -> tuple[list[TrialResult], float]:
    """Run `config.trials` trials of `task`; returns them in seed order and the seconds taken.

    Each trial ends when its env terminates or truncates, or after `max_steps` (capped by
    `config.max_steps`); an env whose trial ends starts the next trial not yet started.
    """
    started = time.perf_counter()
    envs = make_vector_env(task, config, min(config.num_envs, config.trials), make_env)
    policy.reset()
    # The flow-matching noise comes from the global RNG: seed it so a rerun repeats the rollouts.
    torch.manual_seed(config.seed_start)
    bar = tqdm(total=config.trials, desc=f"eval {task}", disable=not progress, leave=False)
    try:
        rollout = _VectorRollout(envs, config, min(max_steps, config.max_steps or max_steps), task)
        rollout.start(prompt)
        while rollout.running:
            rollout.plan(policy)
            bar.update(rollout.step())
    finally:
        bar.close()
        envs.close()
    return rollout.ordered_results(), time.perf_counter() - started
