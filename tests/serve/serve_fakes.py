"""A counting policy and one robot's observation, for the server tests."""

import numpy as np

from selvla.core.constants import OBS_STATE, STATE_DIM, TASK, image_key
from selvla.model import Policy


class CountingPolicy(Policy):
    """A `Policy` that counts its forward passes, to show what never reached the model."""

    calls = 0

    def predict_action_chunk(self, obs, noise=None, skip=True):
        type(self).calls += 1
        return super().predict_action_chunk(obs, noise=noise, skip=skip)


def observation(size: int, seed: int = 0, views=("wrist", "external", "thermal", "tactile")):
    """One robot's observation: noisy frames (the watchdog's healthy case), a state, a prompt."""
    rng = np.random.default_rng(seed)
    obs = {image_key(v): rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for v in views}
    obs[OBS_STATE] = rng.normal(0, 0.3, STATE_DIM).astype(np.float32)
    obs[TASK] = "Sort the batteries."
    return obs
