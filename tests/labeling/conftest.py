"""Shared fixtures of the labeling tests: a toy workflow and an in-memory episode source."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from selvla.core.constants import GRIPPER, OBS_STATE, PHASE, PHASES
from selvla.labeling.workflow import Workflow, load_workflow
from synthetic import make_episode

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
    """Synthetic episodes of a workflow behind the pipeline's `EpisodeSource`: per-frame phases
    step through the workflow (cut at random places drawn from `seed`, or `given_steps`), the
    gripper is closed in steps 1 and 2, the pixels are noise."""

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
        self._episodes = {}
        for meta in self.episodes:
            n = meta.length
            if given_steps is None:
                cuts = np.sort(rng.choice(np.arange(1, n), len(workflow.steps) - 1, replace=False))
                steps = np.searchsorted(cuts, np.arange(n), side="right")
            else:
                steps = np.asarray(given_steps[meta.index])
            phase = np.array([PHASES.index(workflow.phase_names[s]) for s in steps], np.int64)
            episode = make_episode(
                n, meta.index, workflow.task, pixels="noise", phase=phase, prompt=meta.prompt
            )
            episode.state[:, GRIPPER] = np.isin(steps, [1, 2]).astype(np.float32)
            self._steps[meta.index] = steps
            self._episodes[meta.index] = episode

    def steps(self, episode_index: int) -> np.ndarray:
        return self._steps[episode_index]

    def frames(self, episode_index: int, view: str) -> np.ndarray:
        return self._episodes[episode_index].images[view]

    def column(self, key: str, episode_index: int | None = None) -> np.ndarray:
        assert episode_index is not None
        if key == OBS_STATE:
            return self._episodes[episode_index].state
        if key == PHASE:
            return self._episodes[episode_index].phase
        raise KeyError(key)


@pytest.fixture
def make_source():
    """The `FakeSource` class, so a test builds the episodes it needs."""
    return FakeSource
