"""The open-loop probe (`selvla.eval.offline`) on the tiny trained run and its fixture data."""

import math

import pytest
import torch

from selvla.core.errors import InvalidValueError
from selvla.data.dataset import Dataset
from selvla.eval.offline import action_error_by_phase, chunk_error
from selvla.model import Policy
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


def test_error_by_phase_refuses_a_mismatched_dataset(tiny_run, policy):
    with pytest.raises(InvalidValueError, match="horizon"):
        other = Dataset(tiny_run.parent / "data", policy.config.views, policy.config.horizon + 1)
        action_error_by_phase(policy, other)
    with pytest.raises(InvalidValueError, match="label source"):
        action_error_by_phase(policy, _dataset(tiny_run, policy, labels=None))
    with pytest.raises(InvalidValueError, match="stride"):
        action_error_by_phase(policy, _dataset(tiny_run, policy), stride=0)
