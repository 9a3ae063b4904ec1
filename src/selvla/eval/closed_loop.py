"""One closed-loop episode of a policy in one env, step by step, its chunks executed as `selvla
eval` executes them.

For diagnostics that read the simulator between steps or change what the policy sees
(`selvla.eval.explain`, `selvla bench sim --parts imprint`); the vectorised evaluator
(`selvla.eval.rollout`) keeps its envs out of reach. Knows the env only through Gymnasium's API
(and the task's step cap, `WorkCellEnv.max_steps`) and the policy only through
`predict_action_chunk`.
"""

from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from selvla.core.constants import ENV_OBS_AGENT_POS, INFO_TASK
from selvla.eval.rollout import EXECUTE_STEPS, TEMPORAL_ENSEMBLE, chunk_executor, obs_to_batch
from selvla.model.policy import Policy
from selvla.sim import WorkCellEnv


def single(obs: dict[str, Any]) -> dict[str, Any]:
    """One env's observation as a vector env of one would stack it (every entry, and every
    entry of a nested dict such as the pixels, gets a leading batch axis of 1)."""
    return {
        key: {k: np.asarray(x)[None] for k, x in value.items()}
        if isinstance(value, dict)
        else np.asarray(value)[None]
        for key, value in obs.items()
    }


class ClosedLoop:
    """One episode of `policy` in `env` on layout `seed`; iterate `steps()` to run it.

    Before each action `obs` is the observation the action is chosen on and `info` the env's
    info of it; a caller may read the env then, or edit `obs` in place to change what the
    policy sees. After the loop, `info` is the last step's and `length` the steps taken.
    """

    def __init__(
        self,
        policy: Policy,
        env: WorkCellEnv,
        seed: int,
        *,
        execute_steps: int = EXECUTE_STEPS,
        temporal_ensemble: float | None = TEMPORAL_ENSEMBLE,
        max_steps: int | None = None,
        close_hold: int = 0,
    ) -> None:
        self.policy, self.env, self.seed = policy, env, seed
        self.executor = chunk_executor(execute_steps, temporal_ensemble, close_hold=close_hold)
        self.limit = min(max_steps or env.max_steps, env.max_steps)
        self.obs: dict[str, Any] = {}
        self.info: dict[str, Any] = {}
        self.length = 0

    def steps(self, progress: str | None = None) -> Iterator[int]:
        """Run the episode, yielding each step's index before its action is chosen; `progress`
        names a progress bar (None: no bar)."""
        policy, env = self.policy, self.env
        space = env.action_space
        assert isinstance(space, gym.spaces.Box)
        views = tuple(policy.config.views)
        torch.manual_seed(self.seed)  # the flow-matching noise: a rerun repeats the episode
        policy.reset()
        self.obs, self.info = env.reset(seed=self.seed)
        prompt = str(self.info[INFO_TASK])
        # The action executed last, as `selvla eval` hands it (the state after the reset).
        previous = np.asarray(self.obs[ENV_OBS_AGENT_POS], dtype=np.float32)[None]
        for step in tqdm(range(self.limit), desc=progress, disable=progress is None, leave=False):
            yield step
            if self.executor.due(step):
                batch = obs_to_batch(single(self.obs), [0], [prompt], views, previous=previous)
                chunk, _ = policy.predict_action_chunk(batch)
                self.executor.add(step, chunk[0].cpu().numpy())
            action = np.clip(self.executor.action(step), space.low, space.high)
            previous = action.astype(np.float32)[None]
            self.obs, _, terminated, truncated, self.info = env.step(action)
            self.length = step + 1
            if terminated or truncated:
                break
