"""`run_expert`: one scripted demonstration recorded frame by frame as an `Episode`.

Owns the recording loop (frame t = the observation the expert acted on, its action, phase,
oracle labels and the task's hidden variable, which only the skill-ceiling preset reads), and
what the env executes: the expert's action, the same with noise (DART), or another actor's
action while the expert's is recorded as the label (DAgger). Knows nothing of how datasets are
stored, nor of policies (an actor is any callable).
"""

from collections.abc import Callable
from typing import Any

import numpy as np

from selvla.core.constants import (
    ENV_OBS_AGENT_POS,
    ENV_OBS_PIXELS,
    INFO_ORACLE_CAMERAS,
    INFO_PHASE_INDEX,
    INFO_PRIVILEGED_SIGNAL,
    INFO_SUBTASK_SUCCESS,
    VIEWS,
)
from selvla.core.episode import Episode
from selvla.core.errors import InvalidValueError
from selvla.sim.env import WorkCellEnv
from selvla.sim.joint_noise import JointNoise

Actor = Callable[[dict[str, Any], np.ndarray], np.ndarray]
"""`actor(observation, expert_action) -> executed action`: the env's observation of this step
(`ENV_OBS_PIXELS`, `ENV_OBS_AGENT_POS`) and the expert's float32[7] action in it → the float[7]
action the env executes. Called once per step, in order, after the env's reset."""


def run_expert(
    task: str,
    seed: int,
    image_size: int = 64,
    views: tuple[str, ...] = VIEWS,
    env: WorkCellEnv | None = None,
    action_noise: JointNoise | None = None,
    actor: Actor | None = None,
) -> Episode:
    """Roll out the scripted expert on `task` from `seed` until success or truncation.

    With `action_noise` (DART), the env executes the perturbed action while the episode records
    the expert's clean one: frame t's state is where the noise led, its action the expert's
    correction from there. With `actor` (DAgger), the env executes the actor's action and the
    episode records the expert's action in the state the actor led to; the env's expert should
    then be one that reads the world (`WorkCellEnv(expert="recovering")`); so should it for an
    actor that perturbs the expert's actions (`EarlyClose`, recovery demonstrations).

    Args:
        task: a task name.
        seed: layout seed; the same seed gives the same episode.
        image_size: square resolution of every view.
        views: views to record (empty: no images, fast).
        env: an env to reuse (its task, size and views win); built and closed here if None.
        action_noise: noise on the executed joint targets; None executes the clean actions.
        actor: what the env executes instead of the expert's action; at most one of
            `action_noise` and `actor`.
    Returns:
        Episode with T frames: images view → uint8[T, H, W, 3], state/action float32[T, 7],
        phase int64[T], camera_labels {"oracle": float32[T, 3]}, privileged float32[T, 1] (the
        hidden variable as sensed at each frame, `Task.privileged_signal`), success per sub-task.
    """
    if action_noise is not None and actor is not None:
        raise InvalidValueError("run_expert takes action_noise or an actor, not both")
    own = env is None
    env = WorkCellEnv(task, image_size=image_size, views=views) if env is None else env
    try:
        observation, info = env.reset(seed=int(seed))
        images: dict[str, list[np.ndarray]] = {view: [] for view in env.views}
        state, action, phase, oracle, hidden = [], [], [], [], []
        while True:
            command = env.expert_action()
            for view in env.views:
                images[view].append(observation[ENV_OBS_PIXELS][view])
            state.append(observation[ENV_OBS_AGENT_POS])
            action.append(command)
            phase.append(info[INFO_PHASE_INDEX])
            oracle.append(info[INFO_ORACLE_CAMERAS])
            hidden.append(info[INFO_PRIVILEGED_SIGNAL])
            if actor is not None:
                executed = actor(observation, command)
            else:
                executed = command if action_noise is None else action_noise(command)
            observation, _, terminated, truncated, info = env.step(executed)
            if terminated or truncated:
                break
        episode = Episode(
            task=env.task_spec.name,
            prompt=env.task_spec.prompt,
            seed=int(seed),
            images={view: np.stack(frames) for view, frames in images.items()},
            state=np.stack(state).astype(np.float32),
            action=np.stack(action).astype(np.float32),
            phase=np.array(phase, dtype=np.int64),
            camera_labels={"oracle": np.stack(oracle).astype(np.float32)},
            success={name: bool(ok) for name, ok in info[INFO_SUBTASK_SUCCESS].items()},
            privileged=np.array(hidden, dtype=np.float32)[:, None],
        )
        episode.validate()
        return episode
    finally:
        if own:
            env.close()
