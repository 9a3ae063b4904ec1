"""meta/stats.json and per-episode stats agree with numpy on the recorded values."""

import json

import numpy as np
import pyarrow.parquet as pq

from selvla.core.constants import ACTION, OBS_STATE, PHASE, camera_label_key, image_key
from selvla.data import Dataset, stats
from selvla.data.layout import STAT_NAMES


def test_numeric_stats_match_numpy(dataset_root, episodes):
    content = json.loads((dataset_root / "meta/stats.json").read_text())
    state = np.concatenate([e.state for e in episodes]).astype(np.float64)
    got = content[OBS_STATE]
    assert sorted(got) == sorted(STAT_NAMES)
    np.testing.assert_allclose(got["mean"], state.mean(0), rtol=1e-6)
    np.testing.assert_allclose(got["std"], state.std(0), rtol=1e-6)
    np.testing.assert_allclose(got["min"], state.min(0))
    np.testing.assert_allclose(got["max"], state.max(0))
    np.testing.assert_allclose(got["q01"], np.quantile(state, 0.01, axis=0))
    np.testing.assert_allclose(got["q99"], np.quantile(state, 0.99, axis=0))
    assert got["count"] == [40]
    action = np.concatenate([e.action for e in episodes])
    np.testing.assert_allclose(content[ACTION]["q50"], np.median(action, 0), rtol=1e-5)
    assert len(content[PHASE]["mean"]) == 1
    assert len(content[camera_label_key("oracle")]["mean"]) == 3


def test_image_stats_are_per_channel_in_unit_range(dataset_root, episodes):
    content = json.loads((dataset_root / "meta/stats.json").read_text())
    got = content[image_key("external")]
    assert np.asarray(got["mean"]).shape == (3, 1, 1)
    pixels = np.concatenate([e.images["external"] for e in episodes]).reshape(-1, 3) / 255.0
    np.testing.assert_allclose(np.asarray(got["mean"]).ravel(), pixels.mean(0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(got["std"]).ravel(), pixels.std(0), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(got["max"]).ravel(), pixels.max(0), rtol=1e-6)
    assert got["count"] == [40]


def test_per_episode_stats_columns(dataset_root, episodes):
    table = pq.read_table(dataset_root / "meta/episodes/chunk-000/file-000.parquet")
    means = table.column(f"stats/{OBS_STATE}/mean").to_pylist()
    for mean, episode in zip(means, episodes, strict=True):
        np.testing.assert_allclose(mean, episode.state.mean(0), rtol=1e-5)
    assert table.column(f"stats/{OBS_STATE}/count").to_pylist() == [[20], [7], [13]]


def test_aggregate_is_exact_for_mean_std_min_max():
    rng = np.random.default_rng(1)
    parts = [rng.normal(size=(n, 4)) * (i + 1) for i, n in enumerate([5, 50, 17])]
    combined = stats.aggregate([stats.numeric_stats(p) for p in parts])
    exact = stats.numeric_stats(np.concatenate(parts))
    for name in ("mean", "std", "min", "max", "count"):
        np.testing.assert_allclose(combined[name], exact[name], rtol=1e-10)


def test_loader_exposes_stats_usable_by_the_normalizer(dataset_root):
    from selvla.data.normalizer import Normalizer

    dataset = Dataset(dataset_root, horizon=4)
    normalizer = Normalizer.from_stats(
        dataset.stats, modes={OBS_STATE: "mean_std", ACTION: "quantile"}
    )
    sample = dataset[0]
    assert normalizer.normalize(ACTION, sample[ACTION]).shape == (4, 7)


def test_image_stats_histogram_equals_sorting_quantiles():
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 256, (7, 5, 6, 3), dtype=np.uint8)
    frames[..., 1] = rng.integers(100, 120, (7, 5, 6))  # a narrow channel, many ties
    got = stats.image_stats(frames)
    exact = stats.numeric_stats(frames.reshape(-1, 3) / 255.0)
    for name in ("min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99"):
        np.testing.assert_allclose(got[name].ravel(), exact[name], rtol=1e-9, atol=1e-12)
    assert got["count"].tolist() == [7]
