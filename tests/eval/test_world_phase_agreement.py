"""Closed-loop router agreement is scored against the phase read from the world
(`INFO_WORLD_*`), not against the expert's stage machine; an env without it scores its own."""

import json

import numpy as np
import pytest
from eval_fakes import SPEC, FakeEnv, FakePolicy

from selvla.core.constants import (
    INFO_WORLD_ORACLE_CAMERAS,
    INFO_WORLD_PHASE,
    INFO_WORLD_PHASE_INDEX,
    PHASES,
)
from selvla.eval.evaluator import Evaluator
from selvla.eval.rollout import RolloutConfig


class WorldFakeEnv(FakeEnv):
    """FakeEnv whose world-state phase says tactile throughout (the expert's: thermal, then
    tactile)."""

    def _info(self):
        info = super()._info()
        info[INFO_WORLD_PHASE] = PHASES[2]
        info[INFO_WORLD_PHASE_INDEX] = 2
        info[INFO_WORLD_ORACLE_CAMERAS] = np.array([0, 0, 1], np.float32)
        return info


def _router(tmp_path, make_env):
    config = RolloutConfig(
        trials=2, image_size=16, views=("wrist", "thermal"), execute_steps=2, record_trials=0
    )
    evaluator = Evaluator(
        ("fake",), config, tmp_path, progress=False, make_env=make_env, task_spec=lambda t: SPEC
    )
    evaluator.run(FakePolicy())
    return json.loads((tmp_path / "results.json").read_text())["tasks"]["fake"]["router"]


def test_router_agreement_uses_the_world_phase(tmp_path):
    # The fake router's top view is thermal: right on 2 of 6 expert-phase steps, on none of
    # the world-phase ones.
    assert _router(tmp_path / "world", WorldFakeEnv)["top1_in_oracle"] == 0.0
    assert _router(tmp_path / "expert", FakeEnv)["top1_in_oracle"] == pytest.approx(1 / 3)
