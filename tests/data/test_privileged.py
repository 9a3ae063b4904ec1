"""`observation.privileged` (the simulator's hidden variable) through the data part: written as a
float32[1] feature with stats when every episode carries it, returned in samples and batches,
and absent (old datasets keep working) otherwise."""

import numpy as np
import pytest
import torch

from selvla.core.constants import OBS_PRIVILEGED, OBS_STATE
from selvla.data import Dataset, DatasetReader
from selvla.data.writer import WriterConfig
from synthetic import make_episodes, write_dataset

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
        "names": ["hidden_value"],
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
