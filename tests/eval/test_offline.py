"""The open-loop probe (`selvla.eval.offline`) on the tiny trained run and its fixture data."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from selvla.core.errors import InvalidValueError
from selvla.data.dataset import Dataset
from selvla.eval.offline import action_error_by_phase, chunk_error, joint_error, tool_tip_error_mm
from selvla.model import Policy
from selvla.sim import robot
from selvla.sim.kinematics import tcp_position
from selvla.train.run_folder import POLICY_DIR


@pytest.fixture(scope="module")
def policy(tiny_run):
    return Policy.from_pretrained(tiny_run / POLICY_DIR).eval()


def _dataset(tiny_run, policy, **kwargs):
    return Dataset(tiny_run.parent / "data", policy.config.views, policy.config.horizon, **kwargs)


def test_chunk_error_is_the_rms_over_valid_steps_in_normalised_units(policy):
    target = torch.zeros(1, 3, 7)
    predicted = target.clone()
    predicted[0, 0] = 1.0  # step 0 off by 1 raw unit on every dim
    predicted[0, 2] = 50.0  # a padded step: must not count
    is_pad = torch.tensor([[False, False, True]])
    loc_scale = policy.normalizer.normalize("action", torch.ones(7)) - policy.normalizer.normalize(
        "action", torch.zeros(7)
    )
    expected = math.sqrt(float(loc_scale.pow(2).mean()) / 2)  # mean over 2 valid steps
    got = chunk_error(policy, predicted, target, is_pad)
    assert got.shape == (1,)
    assert got.item() == pytest.approx(expected, rel=1e-5)
    assert chunk_error(policy, target, target, is_pad).item() == 0.0


def test_error_by_phase_covers_every_strided_frame_and_repeats_exactly(tiny_run, policy):
    dataset = _dataset(tiny_run, policy)
    first = action_error_by_phase(policy, dataset, stride=3, batch_size=4)
    again = action_error_by_phase(policy, dataset, stride=3, batch_size=4)
    assert first == again  # the same noise for every call: policies are compared fairly
    assert first["frames"] == len(range(0, len(dataset), 3))
    phase = first["tasks"]["battery_sorting"]["phases"]["approaching"]
    assert phase["frames"] == first["frames"]
    assert phase["labels"] == {"external": 1.0, "thermal": 1.0, "tactile": 1.0}
    assert 0 < first["error"] < float("inf")
    router = first["tasks"]["battery_sorting"]["router"]  # labels all 1: any top view agrees
    assert router["steps"] == first["frames"] and router["top1_in_oracle"] == 1.0


def test_the_spread_of_two_draws_is_the_sampler_s_share(tiny_run, policy):
    dataset = _dataset(tiny_run, policy)
    warm = action_error_by_phase(policy, dataset, stride=3, batch_size=4)
    cold = Policy.from_pretrained(tiny_run / POLICY_DIR).eval()
    cold.config = replace(cold.config, noise_temperature=0.0)
    frozen = action_error_by_phase(cold, dataset, stride=3, batch_size=4)
    assert warm["tool_tip_spread_mm"] > 0  # two noise draws, two chunks
    assert frozen["tool_tip_spread_mm"] == 0  # no noise: one chunk per observation
    assert frozen["tool_tip_error_mm"] != warm["tool_tip_error_mm"]


def _chunk(*joint_vectors: np.ndarray, gripper: float = 0.0) -> torch.Tensor:
    """[1, H, 7] raw actions from H joint vectors."""
    rows = [np.append(q, gripper) for q in joint_vectors]
    return torch.tensor(np.stack(rows)[None], dtype=torch.float32)


def test_a_wrist_roll_leaves_the_tool_tip_and_a_shoulder_change_moves_it():
    home = robot.HOME_QPOS
    rolled, shoulder = home.copy(), home.copy()
    rolled[5] += 1.0  # the tool roll spins the tcp about its own axis
    shoulder[1] += 0.01
    is_pad = torch.tensor([[False]])
    assert tool_tip_error_mm(_chunk(rolled), _chunk(home), is_pad).item() == pytest.approx(
        0.0, abs=1e-3
    )
    # 0.01 rad about the shoulder moves the tcp along an arc of radius shoulder → tcp.
    radius = np.linalg.norm(tcp_position(home) - [0.0, 0.0, 0.18])
    got = tool_tip_error_mm(_chunk(shoulder), _chunk(home), is_pad).item()
    assert got == pytest.approx(1000 * 2 * radius * math.sin(0.005), rel=1e-4)
    assert got > 4.0  # ~4.3 mm at home


def test_physical_errors_of_a_perfect_prediction_are_zero_and_pads_do_not_count():
    home = robot.HOME_QPOS
    far = home + 0.5
    target = _chunk(home, home, home, gripper=1.0)
    predicted = _chunk(home, home, far, gripper=0.0)  # the last step is padded
    predicted[0, 0, 6] = 1.0  # step 0 has the right gripper, step 1 is off by 1
    is_pad = torch.tensor([[False, False, True]])
    assert tool_tip_error_mm(target, target, is_pad).item() == 0.0
    assert tool_tip_error_mm(predicted, target, is_pad).item() == 0.0
    per_dim = joint_error(predicted, target, is_pad)
    assert per_dim.shape == (1, 7)
    assert per_dim[0, :6].abs().max().item() == 0.0
    assert per_dim[0, 6].item() == pytest.approx(math.sqrt(0.5))  # RMS of (0, 1)
    assert joint_error(target, target, is_pad).abs().max().item() == 0.0


def test_error_by_phase_reports_physical_units_at_every_level(tiny_run, policy):
    result = action_error_by_phase(policy, _dataset(tiny_run, policy), stride=3, batch_size=4)
    task = result["tasks"]["battery_sorting"]
    phase = task["phases"]["approaching"]
    for entry in (result, task, phase):
        assert len(entry["joint_error_rad"]) == 6
        assert all(0 <= v < float("inf") for v in entry["joint_error_rad"])
        assert 0 <= entry["gripper_error"] < float("inf")
        assert 0 < entry["tool_tip_error_mm"] < float("inf")
    # One phase holds every frame here, so its means are the task's and the whole probe's.
    assert phase["tool_tip_error_mm"] == pytest.approx(result["tool_tip_error_mm"])
    assert phase["joint_error_rad"] == pytest.approx(task["joint_error_rad"])


def test_error_by_phase_refuses_a_mismatched_dataset(tiny_run, policy):
    with pytest.raises(InvalidValueError, match="horizon"):
        other = Dataset(tiny_run.parent / "data", policy.config.views, policy.config.horizon + 1)
        action_error_by_phase(policy, other)
    with pytest.raises(InvalidValueError, match="label source"):
        action_error_by_phase(policy, _dataset(tiny_run, policy, labels=None))
    with pytest.raises(InvalidValueError, match="stride"):
        action_error_by_phase(policy, _dataset(tiny_run, policy), stride=0)
