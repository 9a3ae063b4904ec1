"""The torch loader: sample contract, action chunks padded at episode ends, masks, bad names."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from selvla.core.constants import (
    ACTION,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    EPISODE_INDEX,
    FRAME_INDEX,
    OBS_STATE,
    PHASE,
    TASK,
    VIEWS,
    image_key,
    image_mask_key,
)
from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.data import Dataset, DatasetReader, layout
from selvla.data.dataset import chunk_indices


def test_sample_contract(dataset_root, episodes):
    dataset = Dataset(dataset_root, horizon=5)
    assert len(dataset) == 40
    sample = dataset[22]  # episode 1, frame 2
    for view in VIEWS:
        assert sample[image_key(view)].dtype == torch.uint8
        assert sample[image_key(view)].shape == (16, 16, 3)
        assert sample[image_mask_key(view)].dtype == torch.bool and sample[image_mask_key(view)]
    assert sample[OBS_STATE].dtype == torch.float32 and sample[OBS_STATE].shape == (7,)
    assert sample[ACTION].shape == (5, 7) and sample[ACTION_IS_PAD].shape == (5,)
    assert sample[TASK] == episodes[1].prompt
    assert sample[CAMERA_LABELS].dtype == torch.float32
    np.testing.assert_array_equal(sample[CAMERA_LABELS], episodes[1].camera_labels["oracle"][2])
    np.testing.assert_array_equal(sample[OBS_STATE], episodes[1].state[2])
    assert sample[PHASE].dtype == torch.int64 and int(sample[PHASE]) == episodes[1].phase[2]
    assert (int(sample[EPISODE_INDEX]), int(sample[FRAME_INDEX])) == (1, 2)


def test_action_chunk_is_padded_past_the_episode_end(dataset_root, episodes):
    dataset = Dataset(dataset_root, horizon=6)
    last = episodes[1].action
    sample = dataset[20 + 4]  # episode 1 (7 frames), frame 4: steps 4, 5, 6 exist
    assert sample[ACTION_IS_PAD].tolist() == [False, False, False, True, True, True]
    np.testing.assert_array_equal(sample[ACTION][:3], last[4:7])
    # Padded steps repeat the last action rather than leaking into the next episode.
    np.testing.assert_array_equal(sample[ACTION][3:], np.repeat(last[6:7], 3, axis=0))
    inside = dataset[0]
    assert not inside[ACTION_IS_PAD].any()
    np.testing.assert_array_equal(inside[ACTION], episodes[0].action[:6])


def test_chunk_indices_clip_to_episode_end():
    ends = np.array([3, 3, 3, 5, 5])
    got = chunk_indices(ends, np.arange(5), 3)
    assert got.tolist() == [[0, 1, 2], [1, 2, 2], [2, 2, 2], [3, 4, 4], [4, 4, 4]]


def test_default_collate_gives_the_batch(dataset_root):
    dataset = Dataset(dataset_root, views=("wrist", "tactile"), horizon=4)
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=8, shuffle=True)))
    assert batch[image_key("wrist")].shape == (8, 16, 16, 3)
    assert batch[image_mask_key("tactile")].shape == (8,)
    assert batch[ACTION].shape == (8, 4, 7)
    assert isinstance(batch[TASK], list) and len(batch[TASK]) == 8
    assert image_key("thermal") not in batch


def test_episode_subset_and_no_labels(dataset_root):
    dataset = Dataset(dataset_root, labels=None, episodes=[2])
    assert len(dataset) == 13
    sample = dataset[0]
    assert CAMERA_LABELS not in sample and int(sample[EPISODE_INDEX]) == 2
    with pytest.raises(IndexError):
        dataset[13]


def test_images_come_from_the_cache_on_reopen(dataset_root):
    first = Dataset(dataset_root, views=("thermal",))[5][image_key("thermal")]
    cache = list((dataset_root / layout.CACHE_DIR).glob("*thermal*.npy"))
    assert len(cache) == 1
    again = Dataset(dataset_root, views=("thermal",))
    assert isinstance(again._images["thermal"].files[0], np.memmap)
    assert torch.equal(again[5][image_key("thermal")], first)


def test_recorded_image_mask_zeroes_a_missing_sensor(tmp_path, episodes):
    from synthetic import write_dataset

    root = write_dataset(tmp_path / "ds", episodes)
    path = root / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    mask = np.ones(40, dtype=bool)
    mask[3] = False
    pq.write_table(table.append_column(image_mask_key("thermal"), pa.array(mask)), path)
    dataset = Dataset(root)
    assert not dataset[3][image_mask_key("thermal")]
    assert dataset[3][image_key("thermal")].sum() == 0
    assert dataset[3][image_mask_key("wrist")] and dataset[4][image_mask_key("thermal")]


def test_unknown_view_and_label_source_name_the_closest(dataset_root):
    with pytest.raises(UnknownNameError, match="did you mean 'thermal'"):
        Dataset(dataset_root, views=("wrist", "thermall"))
    with pytest.raises(UnknownNameError, match="did you mean 'oracle'"):
        Dataset(dataset_root, labels="oracel")
    with pytest.raises(UnknownNameError, match="label source 'vlm'"):
        Dataset(dataset_root, labels="vlm")
    with pytest.raises(InvalidValueError, match="horizon"):
        Dataset(dataset_root, horizon=0)
    with pytest.raises(UnknownNameError, match="view 'depth'"):
        DatasetReader(dataset_root).frames(0, "depth")
