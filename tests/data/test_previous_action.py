"""The loader's previous action: the previous frame's action, the state at an episode's start,
never an action of another episode."""

import numpy as np

from selvla.core.constants import ACTION, EPISODE_INDEX, FRAME_INDEX, OBS_PREVIOUS_ACTION, OBS_STATE
from selvla.data.dataset import Dataset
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
