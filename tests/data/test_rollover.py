"""Rollover: with small size limits episodes spread over several data and video files and chunks,
and everything that reads a dataset sees exactly what the one-file layout gives."""

import json
import shutil
from collections import Counter
from itertools import pairwise

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from selvla.core.constants import CAMERA_LABELS, EPISODE_INDEX, FPS, FRAME_INDEX, VIEWS, image_key
from selvla.data import (
    Dataset,
    DatasetReader,
    DatasetWriter,
    WriterConfig,
    add_label_source,
    layout,
)
from selvla.data import labels as labels_module
from selvla.data.layout import BYTES_PER_MB
from synthetic import SIZE, make_episodes, write_dataset

LENGTHS = [20, 7, 13, 9, 16, 11]
ROLLING = WriterConfig(
    image_size=(SIZE, SIZE),
    data_files_size_in_mb=0.01,  # ~2 of these episodes per data file
    video_files_size_in_mb=0.006,  # ~3 episode segments per video file
    chunks_size=2,
)
ONE_PER_FILE = WriterConfig(
    image_size=(SIZE, SIZE),
    data_files_size_in_mb=1e-6,  # smaller than any episode: each gets a file of its own
    video_files_size_in_mb=1e-6,
    chunks_size=4,
)


@pytest.fixture(scope="module")
def six():
    return make_episodes(LENGTHS)


@pytest.fixture(scope="module")
def one_file_root(tmp_path_factory, six):
    return write_dataset(tmp_path_factory.mktemp("one") / "ds", six)


@pytest.fixture(scope="module")
def rolled_root(tmp_path_factory, six):
    """Written in two sessions (interrupted after 2 episodes, then resumed)."""
    root = tmp_path_factory.mktemp("rolled") / "ds"
    with DatasetWriter(root, ROLLING) as writer:
        for episode in six[:2]:
            writer.add_episode(episode)
    with DatasetWriter(root, ROLLING) as writer:
        assert writer.resumed
        for episode in six[2:]:
            writer.add_episode(episode)
        return writer.finalize()


def files(root, pattern):
    """(chunk_index, file_index) of the files matching `pattern`, in order."""
    return sorted(
        (int(p.parent.name.removeprefix("chunk-")), int(p.stem.removeprefix("file-")))
        for p in root.glob(pattern)
    )


def numbered(count, chunks_size):
    """LeRobot's rule: file indices count up in a chunk, then the next chunk starts at file 0."""
    return [divmod(n, chunks_size) for n in range(count)]


def test_an_episode_larger_than_the_limit_gets_its_own_file(tmp_path, six):
    root = write_dataset(tmp_path / "ds", six, config=ONE_PER_FILE)
    expected = [(0, 0), (0, 1), (0, 2), (0, 3), (1, 0), (1, 1)]
    assert files(root, "data/chunk-*/file-*.parquet") == expected
    for view in VIEWS:
        assert files(root, f"videos/{image_key(view)}/chunk-*/file-*.mp4") == expected
    episodes = DatasetReader(root).episodes
    assert [e.data_file for e in episodes] == expected
    for e in episodes:
        for span in e.video_spans.values():
            assert span == (*e.data_file, 0.0, e.length / FPS)


def test_small_limits_roll_over_into_files_and_chunks(rolled_root):
    reader = DatasetReader(rolled_root, cache_dir=None)
    info = json.loads((rolled_root / "meta/info.json").read_text())
    assert (info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (0.01, 0.006)
    assert info["chunks_size"] == 2

    data_files = files(rolled_root, "data/chunk-*/file-*.parquet")
    assert len(data_files) >= 3 and data_files == numbered(len(data_files), 2)  # a second chunk
    for chunk, file in data_files:
        path = layout.data_path(rolled_root, chunk, file)
        held = sorted(set(pq.read_table(path).column(EPISODE_INDEX).to_pylist()))
        assert held == [e.index for e in reader.episodes if e.data_file == (chunk, file)]
        assert held == list(range(held[0], held[-1] + 1))  # consecutive episodes
        assert path.stat().st_size <= 0.01 * BYTES_PER_MB or len(held) == 1
    assert max(Counter(e.data_file for e in reader.episodes).values()) >= 2

    for view in VIEWS:
        key = image_key(view)
        video_files = files(rolled_root, f"videos/{key}/chunk-*/file-*.mp4")
        assert len(video_files) >= 2 and video_files == numbered(len(video_files), 2)
        spans = [e.video_spans[key] for e in reader.episodes]
        for chunk, file in video_files:
            held = [s for s in spans if s[:2] == (chunk, file)]
            size = layout.video_path(rolled_root, key, chunk, file).stat().st_size
            assert size <= 0.006 * BYTES_PER_MB or len(held) == 1
            # Timestamps count from the start of the file and follow each other.
            assert held[0][2] == 0.0
            assert all(a[3] == b[2] for a, b in pairwise(held))
        assert max(Counter(s[:2] for s in spans).values()) >= 2


def test_reader_and_loader_see_what_one_file_gives(rolled_root, one_file_root):
    rolled, one = DatasetReader(rolled_root), DatasetReader(one_file_root, cache_dir=None)
    assert len(files(one_file_root, "data/chunk-*/file-*.parquet")) == 1
    assert rolled.data.equals(one.data)
    # The two datasets are separate lossy encodes of the same images, and libx264 output can
    # differ run to run by a level or two: compare them within codec tolerance, and the loader
    # below exactly against the rolled dataset's own frames.
    frames = {(i, v): rolled.frames(i, v) for i in range(len(LENGTHS)) for v in VIEWS}
    for (i, view), got in frames.items():
        assert got.shape == one.frames(i, view).shape
        assert np.abs(got.astype(int) - one.frames(i, view)).mean() < 3.0, (i, view)
    first = Dataset(rolled_root, horizon=4)
    cached = Dataset(rolled_root, horizon=4)  # every video file now comes from its cache
    for view in VIEWS:  # each video file memory-mapped from its own cache, none joined in memory
        assert len(cached._images[view].files) >= 2
        assert all(isinstance(f, np.memmap) for f in cached._images[view].files)
    reference = Dataset(one_file_root, horizon=4, cache_dir=None)
    assert len(cached) == len(reference) == sum(LENGTHS)
    for item in range(len(reference)):
        for dataset in (first, cached):
            sample, expected = dataset[item], reference[item]
            assert sample.keys() == expected.keys()
            episode, frame = int(expected[EPISODE_INDEX]), int(expected[FRAME_INDEX])
            for view in VIEWS:
                expected[image_key(view)] = torch.from_numpy(frames[(episode, view)][frame])
            for name, value in expected.items():
                if isinstance(value, torch.Tensor):
                    assert torch.equal(sample[name], value), (item, name)
                else:
                    assert sample[name] == value
    assert rolled.stats.keys() == one.stats.keys()
    for key in one.stats:
        for stat, values in one.stats[key].items():
            np.testing.assert_allclose(rolled.stats[key][stat], values, err_msg=f"{key} {stat}")


@pytest.fixture
def rolled_copy(tmp_path, rolled_root):
    copy = tmp_path / "ds"
    shutil.copytree(rolled_root, copy)
    return copy


def vlm_labels(reader):
    rng = np.random.default_rng(3)
    return {e.index: rng.integers(0, 2, (e.length, 3)).astype(np.float32) for e in reader.episodes}


def test_add_label_source_rewrites_every_data_file(rolled_copy):
    videos = {p: p.stat().st_mtime_ns for p in rolled_copy.glob("videos/*/*/*.mp4")}
    labels = vlm_labels(DatasetReader(rolled_copy))
    add_label_source(rolled_copy, "vlm", labels)

    reader = DatasetReader(rolled_copy)
    for path in rolled_copy.glob("data/*/*.parquet"):
        assert "annotation.cameras.vlm" in pq.read_table(path).column_names, path
    for index, values in labels.items():
        np.testing.assert_array_equal(reader.column("annotation.cameras.vlm", index), values)
    dataset = Dataset(rolled_copy, labels="vlm")
    row = reader.episode(4).dataset_from_index + 3
    np.testing.assert_array_equal(dataset[row][CAMERA_LABELS], labels[4][3])
    assert {p: p.stat().st_mtime_ns for p in rolled_copy.glob("videos/*/*/*.mp4")} == videos


def test_add_label_source_that_fails_midway_changes_no_file(rolled_copy, monkeypatch):
    before = {p: p.read_bytes() for p in rolled_copy.glob("**/*.parquet")}
    assert len([p for p in before if p.parts[-3] == "data"]) >= 3
    labels = vlm_labels(DatasetReader(rolled_copy))
    written = []

    def fail_on_the_second_file(table, path):
        written.append(path)
        if len(written) == 2:
            raise OSError("disk full")
        pq.write_table(table, path)

    monkeypatch.setattr(labels_module.pq, "write_table", fail_on_the_second_file)
    with pytest.raises(OSError, match="disk full"):
        add_label_source(rolled_copy, "vlm", labels)
    assert {p: p.read_bytes() for p in rolled_copy.glob("**/*.parquet")} == before
    assert not list(rolled_copy.glob("**/*.tmp"))
    assert DatasetReader(rolled_copy).label_sources == ("oracle",)
