"""Closed-loop rollouts of a policy in vectorised sim envs, with receding-horizon execution.

Owns the loop: reset envs with evaluation seeds, batch observations into the loader's batch
contract, ask the policy for a chunk, execute its first `execute_steps` actions, log router
weights against `info["oracle_cameras"]`, collect sub-task success when an episode ends. Knows
the policy only through `predict_action_chunk` / `reset`, and the sim only through `make_env`.
"""

import functools
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv
from tqdm.auto import tqdm

from selvla.core.constants import (
    OBS_STATE,
    ROUTED_VIEWS,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.errors import InvalidValueError

EVAL_SEED_START = 100_000
"""Evaluation seeds start here; `selvla collect` seeds start at 0, so the two never meet."""


@dataclass(frozen=True)
class RolloutConfig:
    """How to roll out one task.

    Attributes:
        trials: episodes per task, seeds `seed_start .. seed_start + trials - 1`.
        seed_start: first evaluation seed (≥ EVAL_SEED_START keeps eval off training seeds).
        num_envs: parallel envs; 1 runs in-process (SyncVectorEnv), more in subprocesses.
        execute_steps: actions of each predicted chunk executed before replanning.
        max_steps: episode cap in control steps; None = the task's own `max_steps`.
        image_size: side of the rendered images; must match the training data.
        views: the views rendered and handed to the policy.
        record_trials: the first this many trials keep every frame for videos.
        timeline_trials: the first this many trials are plotted (every trial logs its router
            weights, oracle labels and phase per step).
    """

    trials: int = 50
    seed_start: int = EVAL_SEED_START
    num_envs: int = 1
    execute_steps: int = 8
    max_steps: int | None = None
    image_size: int = 64
    views: tuple[str, ...] = ("wrist", "external", "thermal", "tactile")
    record_trials: int = 2
    timeline_trials: int = 4

    def __post_init__(self) -> None:
        for name in ("trials", "num_envs", "execute_steps", "image_size"):
            if getattr(self, name) < 1:
                raise InvalidValueError(f"rollout {name}={getattr(self, name)}: expected >= 1")
        if self.seed_start < 0 or (self.max_steps is not None and self.max_steps < 1):
            raise InvalidValueError("rollout seed_start must be >= 0 and max_steps >= 1")


@dataclass
class Episode:
    """What one trial produced. Arrays are per control step."""

    seed: int
    subtask_success: dict[str, bool]
    steps: int
    weights: np.ndarray  # [T, V-1] router weights (NaN without a router)
    oracle: np.ndarray  # [T, V-1]
    phase: np.ndarray  # [T]
    frames: list[dict[str, np.ndarray]] = field(default_factory=list)


@dataclass
class _Slot:
    trial: int | None = None
    queue: deque = field(default_factory=deque)
    weights: np.ndarray | None = None
    log_w: list = field(default_factory=list)
    log_o: list = field(default_factory=list)
    log_p: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    steps: int = 0


def obs_to_batch(
    obs: dict[str, Any], rows: list[int], prompts: list[str], views: tuple[str, ...]
) -> dict[str, Any]:
    """Vector-env observations of envs `rows` → the data loader's batch contract.

    obs["pixels"][view]: uint8 [E, H, W, 3], obs["agent_pos"]: float32 [E, 7] →
    {image_key(v): uint8 [B, H, W, 3], image_mask_key(v): bool [B], OBS_STATE: float32 [B, 7],
    TASK: list[str] of length B}.
    """
    batch: dict[str, Any] = {}
    for view in views:
        batch[image_key(view)] = torch.from_numpy(np.ascontiguousarray(obs["pixels"][view][rows]))
        batch[image_mask_key(view)] = torch.ones(len(rows), dtype=torch.bool)
    batch[OBS_STATE] = torch.from_numpy(np.asarray(obs["agent_pos"][rows], dtype=np.float32))
    batch[TASK] = [prompts[r] for r in rows]
    return batch


def _item(info: dict[str, Any], key: str, i: int) -> Any:
    value = info[key]
    if isinstance(value, dict):
        return {k: _item(value, k, i) for k in value if not k.startswith("_")}
    return value[i]


def make_vector_env(
    task: str, config: RolloutConfig, num_envs: int, make_env: Callable[..., gym.Env]
) -> SyncVectorEnv | AsyncVectorEnv:
    factory = functools.partial(make_env, task, image_size=config.image_size, views=config.views)
    if num_envs == 1:
        return SyncVectorEnv([factory], autoreset_mode=AutoresetMode.DISABLED)
    # forkserver: a forked child would inherit the parent's EGL context and torch threads.
    return AsyncVectorEnv(
        [factory] * num_envs, autoreset_mode=AutoresetMode.DISABLED, context="forkserver"
    )


@torch.no_grad()
def rollout_task(
    policy: Any,
    task: str,
    config: RolloutConfig,
    *,
    make_env: Callable[..., gym.Env],
    max_steps: int,
    prompt: str,
    progress: bool = True,
) -> tuple[list[Episode], float]:
    """Run `config.trials` episodes of `task`; returns them in seed order and the seconds taken."""
    started = time.perf_counter()
    seeds = [config.seed_start + i for i in range(config.trials)]
    num_envs = min(config.num_envs, config.trials)
    envs = make_vector_env(task, config, num_envs, make_env)
    action_space = envs.single_action_space
    if not isinstance(action_space, gym.spaces.Box):
        raise InvalidValueError(
            f"task {task!r} has action space {action_space}; expected a Box (joint targets)"
        )
    low, high = action_space.low, action_space.high
    cap = min(max_steps, config.max_steps or max_steps)
    results: dict[int, Episode] = {}
    slots = [_Slot(trial=i) for i in range(num_envs)]
    next_trial = num_envs
    prompts = [prompt] * num_envs
    policy.reset()
    # The flow-matching noise comes from the global RNG: seed it so a rerun repeats the rollouts.
    torch.manual_seed(config.seed_start)
    bar = tqdm(total=config.trials, desc=f"eval {task}", disable=not progress, leave=False)
    try:
        first_seeds: list[int | None] = list(seeds[:num_envs])
        obs, info = envs.reset(seed=first_seeds)
        if "task" in info:
            prompts = [str(p) for p in info["task"]]
        while any(s.trial is not None for s in slots):
            need = [i for i, s in enumerate(slots) if s.trial is not None and not s.queue]
            if need:
                batch = obs_to_batch(obs, need, prompts, config.views)
                actions, weights = policy.predict_action_chunk(batch)
                actions = actions.detach().cpu().numpy().astype(np.float32)
                for j, i in enumerate(need):
                    slots[i].queue.extend(actions[j, : config.execute_steps])
                    slots[i].weights = (
                        None if weights is None else weights[j].detach().cpu().numpy()
                    )
            step_actions = np.stack(
                [
                    s.queue.popleft()
                    if s.trial is not None
                    # A finished env with no trial left holds still; its output is ignored.
                    else np.asarray(obs["agent_pos"][i], dtype=np.float32)
                    for i, s in enumerate(slots)
                ]
            )
            # A sampled chunk may leave the joint or gripper range slightly; the env rejects
            # out-of-range actions, a real robot driver would clamp them the same way.
            step_actions = np.clip(step_actions, low, high).astype(np.float32)
            obs, _, terminated, truncated, info = envs.step(step_actions)
            reset_mask = np.zeros(num_envs, dtype=bool)
            reset_seeds: list[int | None] = [None] * num_envs
            for i, slot in enumerate(slots):
                if slot.trial is None:
                    # An idle env (no trial left) still has to be reset when it ends: the
                    # vector env refuses to step a finished env with autoreset disabled.
                    reset_mask[i] = bool(terminated[i] or truncated[i])
                    continue
                slot.steps += 1
                # Every trial logs its router weights (they score the router's agreement);
                # only the first `timeline_trials` are plotted and the first `record_trials` filmed.
                w = slot.weights if slot.weights is not None else np.full(len(ROUTED_VIEWS), np.nan)
                slot.log_w.append(np.asarray(w, dtype=np.float32))
                slot.log_o.append(np.asarray(info["oracle_cameras"][i], dtype=np.float32))
                slot.log_p.append(int(info["phase_index"][i]))
                if slot.trial < config.record_trials:
                    slot.frames.append({v: obs["pixels"][v][i].copy() for v in config.views})
                if terminated[i] or truncated[i] or slot.steps >= cap:
                    success = {k: bool(v) for k, v in _item(info, "subtask_success", i).items()}
                    results[slot.trial] = Episode(
                        seed=seeds[slot.trial],
                        subtask_success=success,
                        steps=slot.steps,
                        weights=np.array(slot.log_w, dtype=np.float32).reshape(
                            -1, len(ROUTED_VIEWS)
                        ),
                        oracle=np.array(slot.log_o, dtype=np.float32).reshape(
                            -1, len(ROUTED_VIEWS)
                        ),
                        phase=np.array(slot.log_p, dtype=np.int64),
                        frames=slot.frames,
                    )
                    bar.update(1)
                    reset_mask[i] = True
                    if next_trial < config.trials:
                        slots[i] = _Slot(trial=next_trial)
                        reset_seeds[i] = seeds[next_trial]
                        next_trial += 1
                    else:
                        slots[i] = _Slot(trial=None)
            if reset_mask.any():
                obs, reset_info = envs.reset(seed=reset_seeds, options={"reset_mask": reset_mask})
                if "task" in reset_info:
                    for row in np.flatnonzero(reset_mask):
                        prompts[row] = str(reset_info["task"][row])
    finally:
        bar.close()
        envs.close()
    return [results[i] for i in range(config.trials)], time.perf_counter() - started
