"""`observation.privileged` (the simulator's hidden variable) through the data part: written as a
float32[1] feature with stats when every episode carries it, returned in samples and batches,
and absent (old datasets keep working) otherwise. A collection that recorded the episode's bit
(before the per-frame signal) counts as lacking it, and a collection never mixes the two."""

import json

import numpy as np
import pytest
import torch

from selvla.core.constants import OBS_PRIVILEGED, OBS_STATE
from selvla.core.errors import DatasetError
from selvla.data import Dataset, DatasetReader, layout
from selvla.data.collect import CollectPlan, collect
from selvla.data.writer import WriterConfig
from synthetic import make_episode, make_episodes, write_dataset

RGB = ("wrist", "external")


def _with_hidden(episodes, values):
    for episode, value in zip(episodes, values, strict=True):
        episode.privileged = np.full((len(episode), 1), value, np.float32)
    return episodes


def test_sim_to_dataset_to_loader_carries_the_hidden_variable(tmp_path):
    sim = pytest.importorskip("selvla.sim")
    episode = sim.run_expert("wire_selection", seed=5, image_size=32, views=RGB)
    assert episode.privileged is not None
    hidden = float(episode.privileged[0, 0])
    config = WriterConfig(views=RGB, image_size=(32, 32), codec="h264-lossless")
    root = write_dataset(tmp_path / "ds", [episode], config=config)

    reader = DatasetReader(root)
    assert reader.has_privileged
    assert reader.features[OBS_PRIVILEGED] == {
        "dtype": "float32",
        "shape": [1],
        "names": ["privileged_signal"],
    }
    assert reader.stats[OBS_PRIVILEGED]["mean"].tolist() == [hidden]
    dataset = Dataset(root, views=RGB, horizon=4)
    sample = dataset[0]
    assert sample[OBS_PRIVILEGED].dtype == torch.float32
    assert sample[OBS_PRIVILEGED].tolist() == [hidden]
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=3)))
    assert batch[OBS_PRIVILEGED].shape == (3, 1)
    assert batch[OBS_PRIVILEGED].flatten().tolist() == [hidden] * 3
    np.testing.assert_array_equal(batch[OBS_STATE].numpy(), episode.state[:3])


def test_each_frame_reads_its_own_episode_hidden_variable(tmp_path):
    episodes = _with_hidden(make_episodes([6, 4, 5]), [1.0, 0.0, 1.0])
    root = write_dataset(tmp_path / "ds", episodes)
    dataset = Dataset(root, horizon=2)
    values = [dataset[i][OBS_PRIVILEGED].item() for i in range(len(dataset))]
    assert values == [1.0] * 6 + [0.0] * 4 + [1.0] * 5
    per_episode = DatasetReader(root).episodes_table()
    assert per_episode.column(f"stats/{OBS_PRIVILEGED}/mean").to_pylist() == [[1], [0], [1]]


def test_a_dataset_without_it_keeps_working(dataset_root):
    reader = DatasetReader(dataset_root)
    assert not reader.has_privileged and OBS_PRIVILEGED not in reader.stats
    assert OBS_PRIVILEGED not in Dataset(dataset_root, horizon=2)[0]


def test_it_is_a_feature_only_when_every_episode_carries_it(tmp_path):
    """A collection resumed from before the simulator recorded it: written without it."""
    episodes = make_episodes([4, 4])
    episodes[1].privileged = np.ones((4, 1), np.float32)
    root = write_dataset(tmp_path / "ds", episodes)
    reader = DatasetReader(root)
    assert not reader.has_privileged
    assert OBS_PRIVILEGED not in reader.data.column_names


def _outdate(root):
    """Rewrite `root`'s info.json as a collection from before the per-frame signal wrote it."""
    info_path = root / layout.INFO_PATH
    info = json.loads(info_path.read_text())
    info["features"][OBS_PRIVILEGED]["names"] = ["hidden_value"]
    info_path.write_text(json.dumps(info))


def test_a_dataset_of_the_episodes_bit_counts_as_lacking_it(tmp_path):
    root = write_dataset(tmp_path / "ds", _with_hidden(make_episodes([4, 4]), [1.0, 0.0]))
    assert DatasetReader(root).has_privileged
    _outdate(root)
    reader = DatasetReader(root)
    assert reader.privileged_outdated and not reader.has_privileged
    assert OBS_PRIVILEGED not in Dataset(root, horizon=2)[0]


def _expert(task, seed, image_size=64, views=(), **options):
    episode = make_episode(6, seed, task, size=image_size)
    episode.images = {v: episode.images[v] for v in views}
    episode.privileged = np.full((6, 1), seed % 2, np.float32)
    return episode


def test_an_unfinished_collection_of_the_episodes_bit_is_not_resumed(tmp_path):
    config = WriterConfig(image_size=(16, 16), views=("wrist",))
    plan = CollectPlan(("battery_sorting",), 2)

    def interrupted(task, seed, **kwargs):
        if seed == 1:
            raise KeyboardInterrupt
        return _expert(task, seed, **kwargs)

    with pytest.raises(KeyboardInterrupt):
        collect(tmp_path / "new", plan, interrupted, config, progress=False)
    progress_path = tmp_path / "new" / layout.PROGRESS_FILE
    progress = json.loads(progress_path.read_text())
    assert progress["state"]["privileged"] == layout.PRIVILEGED_NAME
    del progress["state"]["privileged"]  # its episodes were staged before the signal
    progress_path.write_text(json.dumps(progress))
    with pytest.raises(DatasetError, match=r"unfinished collection from before.*--overwrite"):
        collect(tmp_path / "new", plan, _expert, config, progress=False)
    collect(tmp_path / "new", plan, _expert, config, progress=False, overwrite=True)
    assert DatasetReader(tmp_path / "new").has_privileged
