"""Merging datasets: every episode of every source, in order and exactly (lossless), resumable,
and refused where another merge or a finished dataset is."""

import numpy as np
import pytest

from selvla.core.constants import VIEWS
from selvla.core.errors import DatasetError
from selvla.data.merge import merge, read_episode
from selvla.data.reader import DatasetReader
from selvla.data.writer import DatasetWriter, WriterConfig
from synthetic import make_episodes, write_dataset

CONFIG = WriterConfig(image_size=(16, 16), codec="h264-lossless")


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    root = tmp_path_factory.mktemp("sources")
    first = make_episodes([9, 5], ["battery_sorting", "wire_selection"])
    second = make_episodes([7], ["valve_operation"])
    for episode in second:
        episode.privileged = None
    return [
        (write_dataset(root / "a", first, config=CONFIG), first),
        (write_dataset(root / "b", second, config=CONFIG), second),
    ]


def test_every_episode_of_every_source_comes_back_exactly(tmp_path, sources):
    out = tmp_path / "merged"
    assert merge(out, [path for path, _ in sources], CONFIG, progress=False) == 3
    reader = DatasetReader(out, cache_dir=None)
    originals = [episode for _, episodes in sources for episode in episodes]
    assert [e.length for e in reader.episodes] == [len(e) for e in originals]
    for index, original in enumerate(originals):
        merged = read_episode(reader, index)
        assert (merged.task, merged.prompt, merged.seed) == (
            original.task,
            original.prompt,
            original.seed,
        )
        for view in VIEWS:
            assert np.array_equal(merged.images[view], original.images[view])
        assert np.array_equal(merged.state, original.state)
        assert np.array_equal(merged.action, original.action)
        assert np.array_equal(merged.phase, original.phase)
        assert np.array_equal(merged.camera_labels["oracle"], original.camera_labels["oracle"])


def test_an_interrupted_merge_resumes_after_its_last_episode(tmp_path, sources):
    out = tmp_path / "merged"
    (first_path, _), (second_path, _) = sources
    with DatasetWriter(out, CONFIG) as writer:  # a merge that stopped after one episode
        writer.save_state({"merge": [str(first_path), str(second_path)]})
        writer.add_episode(read_episode(DatasetReader(first_path, cache_dir=None), 0))
    assert merge(out, [path for path, _ in sources], CONFIG, progress=False) == 3
    reader = DatasetReader(out, cache_dir=None)
    assert [e.seed for e in reader.episodes] == [0, 1, 0]


def test_another_merge_or_a_finished_dataset_is_refused(tmp_path, sources):
    (first_path, _), (second_path, _) = sources
    out = tmp_path / "merged"
    with DatasetWriter(out, CONFIG) as writer:
        writer.save_state({"merge": [str(second_path)]})
    with pytest.raises(DatasetError, match="unfinished merge of"):
        merge(out, [first_path], CONFIG, progress=False)
    with pytest.raises(DatasetError):
        merge(first_path, [second_path], CONFIG, progress=False)
    with pytest.raises(DatasetError, match="no source"):
        merge(tmp_path / "none", [], CONFIG, progress=False)
