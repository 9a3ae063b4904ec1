"""Write episodes, read them back: arrays exactly, images within codec tolerance (or exactly)."""

import numpy as np
import pytest

from selvla.core.constants import ACTION, OBS_STATE, PHASE, VIEWS, camera_label_key
from selvla.data import DatasetReader, video
from selvla.data.layout import CODECS
from synthetic import make_episodes, write_dataset


def test_arrays_round_trip_exactly(dataset_root, episodes):
    reader = DatasetReader(dataset_root)
    assert reader.views == VIEWS and reader.label_sources == ("oracle",)
    assert [e.length for e in reader.episodes] == [len(e) for e in episodes]
    for i, episode in enumerate(episodes):
        info = reader.episode(i)
        assert (info.task_name, info.prompt, info.seed) == (episode.task, episode.prompt, i)
        np.testing.assert_array_equal(reader.column(OBS_STATE, i), episode.state)
        np.testing.assert_array_equal(reader.column(ACTION, i), episode.action)
        np.testing.assert_array_equal(reader.column(PHASE, i), episode.phase)
        np.testing.assert_array_equal(
            reader.column(camera_label_key("oracle"), i), episode.camera_labels["oracle"]
        )


def test_images_round_trip_within_lossy_tolerance(dataset_root, episodes):
    reader = DatasetReader(dataset_root, cache_dir=None)
    for i, episode in enumerate(episodes):
        for view in VIEWS:
            frames = reader.frames(i, view)
            assert frames.shape == episode.images[view].shape and frames.dtype == np.uint8
            error = np.abs(frames.astype(int) - episode.images[view])
            # RGB → yuv420p → RGB alone costs ~1.6 levels (chroma subsampling, limited range);
            # crf 18 adds ~0.1 (measured: crf 0 1.62, crf 18 1.74 on 64×64 gradients).
            assert error.mean() < 3.0, (i, view, error.mean())
            assert np.percentile(error, 99) <= 10


def test_lossless_codec_round_trips_images_exactly(tmp_path):
    episodes = make_episodes([9, 5])
    episodes[1].images["tactile"][:, 3:7, 3:7] = [255, 0, 0]  # a sharp red square
    root = write_dataset(tmp_path / "ds", episodes, codec="h264-lossless")
    reader = DatasetReader(root)
    for i, episode in enumerate(episodes):
        for view in VIEWS:
            np.testing.assert_array_equal(reader.frames(i, view), episode.images[view])


def test_segments_concatenate_without_reencoding(tmp_path):
    rng = np.random.default_rng(0)
    segments, parts = [], []
    for i, n in enumerate([4, 9, 2]):
        frames = rng.integers(0, 256, (n, 16, 16, 3), dtype=np.uint8)
        path = tmp_path / f"s{i}.mp4"
        video.encode_frames(path, frames, 15, CODECS["h264"])
        segments.append(path)
        parts.append(video.decode(path, 15))
    spans = video.concatenate(segments, tmp_path / "all.mp4", 15)
    assert spans == [(0.0, 4 / 15), (4 / 15, 13 / 15), (13 / 15, 1.0)]
    # Packet copy: the joined file decodes to exactly the frames of its parts.
    np.testing.assert_array_equal(video.decode(tmp_path / "all.mp4", 15), np.concatenate(parts))


@pytest.mark.parametrize("codec", ["h264", "av1"])
def test_every_lossy_codec_decodes_to_the_recorded_frame_count(tmp_path, codec):
    frames = make_episodes([11])[0].images["wrist"]
    if codec == "av1":  # SVT-AV1 needs at least 64×64 frames
        frames = np.repeat(np.repeat(frames, 4, axis=1), 4, axis=2)
    video.encode_frames(tmp_path / "v.mp4", frames, 15, CODECS[codec])
    decoded = video.decode(tmp_path / "v.mp4", 15)
    assert decoded.shape == frames.shape
    assert np.abs(decoded.astype(int) - frames).mean() < 3.0
