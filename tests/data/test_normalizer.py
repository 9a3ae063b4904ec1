import numpy as np
import pytest
import torch

from selvla.core.constants import ACTION, OBS_STATE
from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.data.normalizer import Normalizer


def _stats(values: np.ndarray) -> dict:
    return {
        "mean": values.mean(0).tolist(),
        "std": values.std(0).tolist(),
        "min": values.min(0).tolist(),
        "max": values.max(0).tolist(),
        "q01": np.quantile(values, 0.01, axis=0).tolist(),
        "q99": np.quantile(values, 0.99, axis=0).tolist(),
    }


@pytest.fixture
def stats():
    rng = np.random.default_rng(0)
    return {
        OBS_STATE: _stats(rng.normal(2.0, 3.0, size=(1000, 7))),
        ACTION: _stats(rng.uniform(-1.0, 5.0, size=(1000, 7))),
    }


def test_mean_std_and_quantile_maps(stats):
    norm = Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "quantile"})
    mean = torch.tensor(stats[OBS_STATE]["mean"])
    std = torch.tensor(stats[OBS_STATE]["std"])
    assert torch.allclose(norm.normalize(OBS_STATE, mean + std), torch.ones(7), atol=1e-5)
    q01, q99 = torch.tensor(stats[ACTION]["q01"]), torch.tensor(stats[ACTION]["q99"])
    assert torch.allclose(norm.normalize(ACTION, q01), -torch.ones(7), atol=1e-5)
    assert torch.allclose(norm.normalize(ACTION, q99), torch.ones(7), atol=1e-5)


def test_unnormalize_inverts_normalize_on_batched_chunks(stats):
    norm = Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "min_max"})
    x = torch.randn(4, 16, 7)
    assert torch.allclose(norm.unnormalize(ACTION, norm.normalize(ACTION, x)), x, atol=1e-5)


def test_config_and_state_dict_rebuild_the_same_normaliser(stats):
    norm = Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "quantile"})
    rebuilt = Normalizer.from_config(norm.config())
    rebuilt.load_state_dict(norm.state_dict())
    x = torch.randn(3, 7)
    assert torch.equal(rebuilt.normalize(ACTION, x), norm.normalize(ACTION, x))


def test_constant_feature_does_not_divide_by_zero():
    stats = {ACTION: {"q01": [1.0, 2.0], "q99": [1.0, 2.0]}}
    norm = Normalizer.from_stats(stats, {ACTION: "quantile"})
    assert torch.isfinite(norm.normalize(ACTION, torch.tensor([1.0, 3.0]))).all()


def test_bad_mode_missing_stat_and_unknown_key_are_named(stats):
    with pytest.raises(UnknownNameError, match="did you mean 'quantile'"):
        Normalizer.from_stats(stats, {ACTION: "quantil"})
    with pytest.raises(InvalidValueError, match="lack \\['q01', 'q99'\\]"):
        Normalizer.from_stats({ACTION: {"mean": [0.0]}}, {ACTION: "quantile"})
    norm = Normalizer.from_stats(stats, {ACTION: "quantile"})
    with pytest.raises(UnknownNameError, match=r"normalised feature 'observation\.state'"):
        norm.normalize(OBS_STATE, torch.zeros(7))
