"""A throwaway env, task spec and policy, so that the evaluator is tested without MuJoCo."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import torch

from selvla.core.constants import OBS_STATE, PHASES, TASK, image_key

SPEC = SimpleNamespace(prompt="Do the fake task.", subtasks=("first", "second"), max_steps=50)


class FakeEnv(gym.Env):
    """Moves joint 0 toward the action; 'first' succeeds when it passes 0.5, 'second' never.
    Ends after `length` steps; the oracle marks thermal in the first half, tactile after."""

    def __init__(self, task: str, image_size: int = 16, views=("wrist", "thermal"), length=6):
        self.views, self.size, self.length = tuple(views), image_size, length
        box = gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Dict({v: box for v in self.views}),
                "agent_pos": gym.spaces.Box(-10, 10, (7,), np.float32),
            }
        )
        self.action_space = gym.spaces.Box(-10, 10, (7,), np.float32)

    def _obs(self):
        shade = self.shade
        pixels = {v: np.full((self.size, self.size, 3), shade, np.uint8) for v in self.views}
        return {"pixels": pixels, "agent_pos": self.q.copy()}

    def _info(self):
        early = self.t < self.length // 2
        return {
            "task": SPEC.prompt,
            "phase": PHASES[0 if early else 1],
            "phase_index": 0 if early else 1,
            "oracle_cameras": np.array([0, 1, 0] if early else [0, 0, 1], np.float32),
            "subtask_success": {"first": bool(self.q[0] > 0.5), "second": False},
            "is_success": False,
            "progress": {"steps_taken": float(self.t)},
        }

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.shade = int(np.random.default_rng(seed).integers(0, 255))  # fixed per layout
        self.t, self.q = 0, np.zeros(7, np.float32)
        return self._obs(), self._info()

    def step(self, action):
        self.t += 1
        self.q = (0.5 * self.q + 0.5 * np.asarray(action, np.float32)).astype(np.float32)
        return self._obs(), 0.0, self.t >= self.length, False, self._info()


class FakePolicy:
    """Drives joint 0 past 0.5 exactly when the layout's image is bright."""

    def __init__(self):
        self.calls = 0
        self.resets = 0

    def reset(self):
        self.resets += 1

    def predict_action_chunk(self, obs):
        self.calls += 1
        state = obs[OBS_STATE]
        assert isinstance(obs[TASK], list) and obs[TASK][0] == SPEC.prompt
        shade = obs[image_key("wrist")][:, 0, 0, 0].float()
        actions = torch.zeros(len(state), 4, 7)
        actions[:, :, 0] = (shade > 127).float()[:, None] * 2.0
        weights = torch.tensor([[0.2, 0.5, 0.3]]).repeat(len(state), 1)
        return actions, weights
