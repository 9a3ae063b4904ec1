"""The aim probe: queries at fixed offsets into every stage, and a policy's chunk end scored
against where the expert's own actions lead."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from selvla.core.constants import image_key
from selvla.core.errors import InvalidValueError
from selvla.eval.aim_probe import aim_queries, probe_aim
from selvla.sim import robot
from selvla.sim.decisions import Rollout
from selvla.sim.kinematics import tcp_position

T, H, LAYOUTS = 16, 4, 5
STILL = 5
STAGES = np.array([0] * STILL + [1] * (T - STILL))
TARGETS = np.linspace(-0.6, 0.6, LAYOUTS)
"""Base-joint angle (rad) each layout's expert swings to in stage 1: its target's direction."""


def rollout(layout: int) -> Rollout:
    """Stage 0 holds the arm at home for a horizon and more; stage 1 swings its base joint towards
    this layout's target. The wrist image's first pixel carries the layout and the frame (what a
    reading policy sees)."""
    action = np.zeros((T, 7), np.float32)
    action[:, :6] = robot.HOME_QPOS
    action[STILL:, 0] += TARGETS[layout] * np.linspace(0.1, 1.0, T - STILL)
    images = np.zeros((T, 8, 8, 3), np.uint8)
    images[:, 0, 0, 0] = layout
    images[:, 0, 0, 1] = np.arange(T)
    return Rollout(
        hidden=0,
        signal=np.zeros(T, np.float32),
        stage=STAGES,
        world_stage=STAGES,
        action=action,
        state=np.zeros((T, 7), np.float32),
        images={"wrist": images},
    )


ROLLOUTS = [rollout(layout) for layout in range(LAYOUTS)]


def expert_chunk(layout: int, frame: int) -> np.ndarray:
    """The expert's next H actions from `frame`, the last repeated past the episode's end."""
    actions = ROLLOUTS[layout].action
    rows = [actions[min(frame + k, T - 1)] for k in range(H)]
    return np.stack(rows)


class Reader:
    """Reads the layout and frame from the image and goes exactly where its expert goes; or,
    `blind`, goes where the experts go on average, whatever the image shows."""

    def __init__(self, blind: bool = False):
        self.blind = blind
        self.config = SimpleNamespace(horizon=H, action_dim=7)

    def predict_action_chunk(self, batch, noise):
        pixels = batch[image_key("wrist")].numpy()[:, 0, 0]
        chunks = []
        for layout, frame in pixels[:, :2].astype(int):
            if self.blind:
                chunks.append(np.mean([expert_chunk(k, frame) for k in range(LAYOUTS)], 0))
            else:
                chunks.append(expert_chunk(layout, frame))
        return torch.from_numpy(np.stack(chunks).astype(np.float32)), None


def test_queries_are_the_frames_at_each_offset_into_every_stage_that_lasts_that_long():
    queries = aim_queries(ROLLOUTS, horizon=H, offsets=(0, 8))
    assert {(q.stage, q.offset, q.frame) for q in queries} == {(0, 0, 0), (1, 0, 5), (1, 8, 13)}
    assert len(queries) == 3 * LAYOUTS
    late = next(q for q in queries if q.frame == 13)
    assert len(late.own) == T - 13  # the episode ends before the horizon does


def test_a_policy_that_reads_the_layout_aims_where_its_expert_goes():
    rows = probe_aim(Reader(), "valve_operation", aim_queries(ROLLOUTS, H))
    swing = next(r for r in rows if r["stage"] == 1 and r["offset"] == 0)
    assert swing["rms_x_mm"] == pytest.approx(0, abs=1e-6)
    assert swing["rms_y_mm"] == pytest.approx(0, abs=1e-6)
    assert swing["spread_y_mm"] > 5 and swing["r_y"] == pytest.approx(1.0)
    still = next(r for r in rows if r["stage"] == 0)
    assert still["phase"] == "approaching" and still["n"] == LAYOUTS
    assert still["r_x"] is None and still["r_y"] is None  # every expert aims at one point


def test_a_blind_policy_misses_by_the_spread_of_the_targets():
    rows = probe_aim(Reader(blind=True), "valve_operation", aim_queries(ROLLOUTS, H))
    swing = next(r for r in rows if r["stage"] == 1 and r["offset"] == 0)
    # Reference: the expert's aims across layouts; the blind chunk ends at their mean joints.
    ends = tcp_position(np.stack([expert_chunk(k, STILL)[-1, :6] for k in range(LAYOUTS)]))
    blind = tcp_position(np.mean([expert_chunk(k, STILL) for k in range(LAYOUTS)], 0)[-1:, :6])[0]
    expected = np.sqrt(np.mean((ends - blind) ** 2, axis=0)) * 1000.0
    assert swing["rms_y_mm"] == pytest.approx(expected[1], rel=1e-4)
    assert swing["rms_y_mm"] > 0.5 * swing["spread_y_mm"] > 0
    assert swing["r_y"] is None  # its aim does not move with the layout at all


def test_no_query_is_a_clear_error():
    with pytest.raises(InvalidValueError, match="battery_sorting"):
        probe_aim(Reader(), "battery_sorting", [])
