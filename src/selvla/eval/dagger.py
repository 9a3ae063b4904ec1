"""DAgger data: a trained policy drives the work cell, the recovering expert labels every state.

One DAgger round (Ross et al. 2011) collects the states a policy visits and labels each with what
the expert would do there; the policy is then trained again on its demonstrations and these. The
scripted expert cannot label such states (it plans from its own commands, by a clock); the
recovering expert (`selvla.sim.recovering_expert`) reads the world and resumes from whatever the
policy did, so it is the labeller here.

`DaggerExpert` is a collection `Expert` (`selvla.data.collect`): `expert(task, seed, ...)` runs
one episode on layout `seed` with the policy's actions executed (chunks executed as the
evaluator executes them) and returns it as an `Episode` whose actions are the expert's labels. The
episode's `success` is the policy's; collect such episodes with `CollectPlan(keep_failed=True)`,
since a failed rollout's labels are the most useful ones.

Knows the policy only as an `InferencePolicy`.
"""

from collections.abc import Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch

from selvla.core.constants import ENV_OBS_AGENT_POS, GRIPPER, VIEWS
from selvla.core.episode import Episode
from selvla.core.errors import InvalidValueError, check_name
from selvla.core.inference import InferencePolicy
from selvla.eval.closed_loop import single
from selvla.eval.rollout import (
    EXECUTE_STEPS,
    TEMPORAL_ENSEMBLE,
    check_coefficient,
    chunk_executor,
    obs_to_batch,
)
from selvla.sim import WorkCellEnv, make_env, run_expert
from selvla.sim.robot import binary_gripper

GRIPPER_LABELS = ("expert", "executed")
"""Where a DAgger frame's gripper label comes from (`DaggerExpert(gripper_label=...)`)."""

DAGGER_FIRST_SEED = 20_000
"""Layouts of DAgger rollouts count up from here per task: training seeds, apart from the
demonstrations (0..), the tolerance sweep (50000..), the test (100000..), the open-loop probe's
held-out demonstrations (200000..) and the validation seeds (300000..)."""


class DaggerExpert:
    """`expert(task, seed, image_size=64, views=..., action_noise=0.0, early_close=0.0,
    grasp_settle=0) -> Episode`: `policy` acts, the recovering expert labels (settling at each
    grasp pose for `grasp_settle` steps, as the demonstrations' expert did).

    Args:
        policy: the policy whose states are labelled; it must read `views` at the image size
            asked for.
        execute_steps / temporal_ensemble: how the policy's chunks are executed, as the
            evaluator executes them (`selvla.eval.rollout.chunk_executor`; by default
            temporally ensembled, a query every step).
        max_steps: rollout cap in control steps; None = each task's own.
        gripper_label: "expert", every label is the recovering expert's; or "executed", the
            expert labels the arm only and each frame's gripper label is the gripper command
            the policy executed there (binary), which tells whether the expert's gripper labels
            are what harms a round.
    """

    def __init__(
        self,
        policy: InferencePolicy,
        execute_steps: int = EXECUTE_STEPS,
        max_steps: int | None = None,
        gripper_label: str = "expert",
        temporal_ensemble: float | None = TEMPORAL_ENSEMBLE,
    ) -> None:
        if execute_steps < 1:
            raise InvalidValueError(f"DAgger execute_steps={execute_steps}: expected >= 1")
        check_name("gripper_label", gripper_label, GRIPPER_LABELS)
        check_coefficient(temporal_ensemble)
        self.policy, self.execute_steps, self.max_steps = policy, int(execute_steps), max_steps
        self.temporal_ensemble = temporal_ensemble
        self.gripper_label = gripper_label
        self._env: WorkCellEnv | None = None
        self._key: tuple[Any, ...] | None = None

    def __call__(
        self,
        task: str,
        seed: int,
        image_size: int = 64,
        views: Sequence[str] = VIEWS,
        action_noise: float = 0.0,
        early_close: float = 0.0,
        grasp_settle: int = 0,
    ) -> Episode:
        if action_noise or early_close:
            raise InvalidValueError(
                f"DAgger rollouts take no action noise or early close (got {action_noise}, "
                f"{early_close}): the policy's own errors are what they collect"
            )
        views = tuple(views)
        key = (task, image_size, views, grasp_settle)
        if key != self._key:
            self.close()
            env = make_env(
                task,
                image_size=image_size,
                views=views,
                expert="recovering",
                max_steps=self.max_steps,
                grasp_settle=grasp_settle,
            )
            self._env, self._key = cast(WorkCellEnv, env.unwrapped), key
        assert self._env is not None
        self.policy.reset()
        executed: list[float] = []
        actor = self._actor(self._env, views, executed)
        episode = run_expert(task, seed, env=self._env, actor=actor)
        if self.gripper_label == "executed":
            episode.action[:, GRIPPER] = [binary_gripper(g) for g in executed[: len(episode)]]
        return episode

    def _actor(self, env: WorkCellEnv, views: tuple[str, ...], executed: list[float]) -> Any:
        """One episode's actor: the policy's chunks executed as the evaluator executes them,
        clipped to the action space as it clips them; appends each executed gripper command to
        `executed` (so its length is the step)."""
        executor = chunk_executor(self.execute_steps, self.temporal_ensemble)
        space = cast(gym.spaces.Box, env.action_space)
        low, high = space.low, space.high
        previous: list[np.ndarray] = []  # the action executed last (the state before the first)

        def act(observation: dict[str, Any], label: np.ndarray) -> np.ndarray:
            if not previous:
                previous.append(np.asarray(observation[ENV_OBS_AGENT_POS], dtype=np.float32))
            step = len(executed)
            if executor.due(step):
                batch = obs_to_batch(
                    single(observation),
                    [0],
                    [env.task_spec.prompt],
                    views,
                    hidden=np.array([env.privileged_signal], dtype=np.float32),
                    previous=previous[0][None],
                )
                with torch.no_grad():
                    actions, _ = self.policy.predict_action_chunk(batch)
                executor.add(step, actions[0].detach().cpu().numpy().astype(np.float32))
            previous[0] = np.clip(executor.action(step), low, high).astype(np.float32)
            executed.append(float(previous[0][GRIPPER]))
            return previous[0]

        return act

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env, self._key = None, None
