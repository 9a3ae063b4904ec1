"""What the loader derives from the actions: the previous action (the previous frame's action,
the state at an episode's start, never an action of another episode) and the statistics of the
delta-action chunks."""

import numpy as np

from selvla.core.constants import ACTION, EPISODE_INDEX, FRAME_INDEX, OBS_PREVIOUS_ACTION, OBS_STATE
from selvla.core.delta_actions import DELTA_ACTION
from selvla.data.dataset import Dataset
from selvla.data.stats import numeric_stats
from synthetic import make_episodes, write_dataset


def test_the_previous_action_is_the_last_frames_action_within_an_episode(tmp_path):
    episodes = make_episodes([5, 4])
    root = write_dataset(tmp_path / "ds", episodes)
    dataset = Dataset(root, views=("wrist",), horizon=2, labels=None, cache_dir=None)
    for i in range(len(dataset)):
        sample = dataset[i]
        episode = episodes[int(sample[EPISODE_INDEX])]
        frame = int(sample[FRAME_INDEX])
        previous = sample[OBS_PREVIOUS_ACTION].numpy()
        expected = episode.state[0] if frame == 0 else episode.action[frame - 1]
        assert np.allclose(previous, expected), (i, frame)
        if frame == 0:
            assert np.allclose(previous, sample[OBS_STATE].numpy())
        else:
            assert not np.allclose(previous, sample[ACTION][0].numpy())


def test_delta_statistics_cover_every_chunk_relative_to_its_state(tmp_path):
    episodes = make_episodes([5, 4])
    root = write_dataset(tmp_path / "ds", episodes)
    dataset = Dataset(root, views=("wrist",), horizon=3, labels=None, cache_dir=None)
    offsets = []
    for episode in episodes:
        for t in range(len(episode.action)):
            for k in range(t, min(t + 3, len(episode.action))):  # padded steps left out
                offsets.append(episode.action[k] - np.r_[episode.state[t][:6], 0.0])
    expected = numeric_stats(np.array(offsets))
    stats = dataset.stats[DELTA_ACTION]
    assert stats["count"][0] == len(offsets) == 5 * 3 - 3 + 4 * 3 - 3
    for name in ("min", "max", "mean", "std", "q01", "q99"):
        assert np.allclose(stats[name], expected[name], atol=1e-6), name
    assert ACTION in dataset.stats and DELTA_ACTION not in dataset.reader.stats
