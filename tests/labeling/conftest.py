"""Shared fixtures of the labeling tests: a toy workflow and an in-memory episode source."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from selvla.core.constants import OBS_STATE, PHASE, PHASES
from selvla.labeling.workflow import Workflow, load_workflow

GOLDEN = Path(__file__).parent / "golden"


@pytest.fixture
def toy_workflow() -> Workflow:
    return load_workflow(GOLDEN / "toy_workflow.yaml")


@dataclass
class Meta:
    index: int
    prompt: str
    task_name: str
    length: int


class FakeSource:
    """Episodes of the toy workflow: per-frame phases stepping through it, random pixels."""

    def __init__(
        self,
        workflow: Workflow,
        lengths: list[int],
        seed: int = 0,
        given_steps: list[np.ndarray] | None = None,
    ) -> None:
        rng = np.random.default_rng(seed)
        self.episodes = [
            Meta(i, "Pick the warm cube.", workflow.task, n) for i, n in enumerate(lengths)
        ]
        self._steps = {}
        self._frames = {}
        self._state = {}
        for meta in self.episodes:
            n = meta.length
            cuts = np.sort(rng.choice(np.arange(1, n), len(workflow.steps) - 1, replace=False))
            steps = np.searchsorted(cuts, np.arange(n), side="right")
            if given_steps is not None:
                steps = np.asarray(given_steps[meta.index])
            self._steps[meta.index] = steps
            self._frames[meta.index] = {
                v: rng.integers(0, 255, (n, 16, 16, 3), dtype=np.uint8)
                for v in ("wrist", "external", "thermal", "tactile")
            }
            state = rng.normal(size=(n, 7)).astype(np.float32)
            state[:, 6] = np.isin(steps, [1, 2]).astype(np.float32)
            self._state[meta.index] = state
        names = workflow.phase_names
        self._phase = {
            e: np.array([PHASES.index(names[s]) for s in steps], np.int64)
            for e, steps in self._steps.items()
        }

    def steps(self, episode_index: int) -> np.ndarray:
        return self._steps[episode_index]

    def frames(self, episode_index: int, view: str) -> np.ndarray:
        return self._frames[episode_index][view]

    def column(self, key: str, episode_index: int | None = None) -> np.ndarray:
        assert episode_index is not None
        if key == OBS_STATE:
            return self._state[episode_index]
        if key == PHASE:
            return self._phase[episode_index]
        raise KeyError(key)


@pytest.fixture
def make_source():
    """The `FakeSource` class, so a test builds the episodes it needs."""
    return FakeSource
