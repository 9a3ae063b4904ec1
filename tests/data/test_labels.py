"""add_label_source: a new `annotation.cameras.<source>` without touching the videos."""

import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from selvla.core.constants import CAMERA_LABELS, ROUTED_VIEWS, camera_label_key
from selvla.core.errors import DatasetError, InvalidValueError
from selvla.data import Dataset, DatasetReader, add_label_source


@pytest.fixture
def root(tmp_path, dataset_root):
    copy = tmp_path / "ds"
    shutil.copytree(dataset_root, copy)
    return copy


def vlm_labels(reader, value=None):
    rng = np.random.default_rng(7)
    return {
        e.index: (
            np.full((e.length, 3), value, np.float32)
            if value is not None
            else rng.integers(0, 2, (e.length, 3)).astype(np.float32)
        )
        for e in reader.episodes
    }


def test_adds_feature_column_stats_and_keeps_videos(root):
    videos = {p: p.stat().st_mtime_ns for p in root.glob("videos/*/*/*.mp4")}
    caches = sorted(p.name for p in (root / ".selvla_cache").glob("*.npy"))
    labels = vlm_labels(DatasetReader(root))
    add_label_source(root, "vlm", labels)

    reader = DatasetReader(root)
    assert reader.label_sources == ("oracle", "vlm")
    feature = reader.features[camera_label_key("vlm")]
    assert feature == {"dtype": "float32", "shape": [3], "names": list(ROUTED_VIEWS)}
    for index, values in labels.items():
        np.testing.assert_array_equal(reader.column(camera_label_key("vlm"), index), values)
    everything = np.concatenate(list(labels.values()))
    np.testing.assert_allclose(reader.stats[camera_label_key("vlm")]["mean"], everything.mean(0))
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    assert f"stats/{camera_label_key('vlm')}/q99" in episodes.column_names
    assert {p: p.stat().st_mtime_ns for p in root.glob("videos/*/*/*.mp4")} == videos
    dataset = Dataset(root, labels="vlm")
    np.testing.assert_array_equal(dataset[21][CAMERA_LABELS], labels[1][1])
    assert sorted(p.name for p in (root / ".selvla_cache").glob("*.npy")) == caches
    data = pq.read_table(root / "data/chunk-000/file-000.parquet")
    assert (
        camera_label_key("vlm")
        in json.loads(data.schema.metadata[b"huggingface"])["info"]["features"]
    )


def test_existing_source_needs_overwrite(root):
    reader = DatasetReader(root)
    with pytest.raises(DatasetError, match="'oracle' exists; pass overwrite=True"):
        add_label_source(root, "oracle", vlm_labels(reader, 1.0))
    add_label_source(root, "oracle", vlm_labels(reader, 1.0), overwrite=True)
    assert DatasetReader(root).column(camera_label_key("oracle")).min() == 1.0


def test_bad_labels_are_refused_and_nothing_changes(root):
    before = (root / "data/chunk-000/file-000.parquet").read_bytes()
    reader = DatasetReader(root)
    labels = vlm_labels(reader)
    with pytest.raises(InvalidValueError, match=r"missing \[2\]"):
        add_label_source(root, "vlm", {k: v for k, v in labels.items() if k != 2})
    with pytest.raises(InvalidValueError, match=r"labels\[1\].*expected shape \[7, 3\]"):
        add_label_source(root, "vlm", {**labels, 1: labels[1][:5]})
    with pytest.raises(InvalidValueError, match=r"must lie in \[0, 1\]"):
        add_label_source(root, "vlm", {**labels, 0: labels[0] + 2})
    with pytest.raises(InvalidValueError, match="label source 'V L M'"):
        add_label_source(root, "V L M", labels)
    assert (root / "data/chunk-000/file-000.parquet").read_bytes() == before
