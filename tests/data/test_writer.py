"""Safe writing: an interrupted write never loads, a rerun resumes, replacing needs overwrite."""

import json

import numpy as np
import pytest

from selvla.core.constants import OBS_STATE
from selvla.core.errors import DatasetError, InvalidValueError
from selvla.data import DatasetReader, DatasetWriter, WriterConfig, layout
from synthetic import SIZE, make_episode, make_episodes, write_dataset

CONFIG = WriterConfig(image_size=(SIZE, SIZE))


def test_interrupted_write_refuses_to_load_then_resumes(tmp_path):
    root = tmp_path / "ds"
    episodes = make_episodes([6, 9, 4])
    writer = DatasetWriter(root, CONFIG)
    writer.add_episode(episodes[0])
    writer.add_episode(episodes[1])
    writer.close()  # the process dies here: no finalize

    with pytest.raises(DatasetError, match=r"unfinished.*resume"):
        DatasetReader(root)

    with DatasetWriter(root, CONFIG) as resumed:
        assert resumed.resumed and len(resumed.episodes) == 2
        resumed.add_episode(episodes[2])
        resumed.finalize()
    reader = DatasetReader(root)
    assert [e.length for e in reader.episodes] == [6, 9, 4]
    for i, episode in enumerate(episodes):
        np.testing.assert_array_equal(reader.column(OBS_STATE, i), episode.state)
    assert not (root / layout.STAGING_DIR).exists() and not (root / layout.PROGRESS_FILE).exists()


def test_half_written_episode_is_dropped_on_resume(tmp_path):
    root = tmp_path / "ds"
    episodes = make_episodes([5, 8])
    with DatasetWriter(root, CONFIG) as writer:
        writer.add_episode(episodes[0])
    # A crash while staging episode 1: some of its files exist, the progress file lacks it.
    (root / layout.STAGING_DIR / "episode-000001.npz").write_bytes(b"partial")
    (root / layout.STAGING_DIR / "episode-000001.wrist.mp4").write_bytes(b"partial")
    (root / layout.STAGING_DIR / ".episode-000001.tactile.mp4.x.tmp").write_bytes(b"partial")
    with DatasetWriter(root, CONFIG) as writer:
        assert len(writer.episodes) == 1
        assert sorted(p.name for p in writer.staging.iterdir() if "000001" in p.name) == []
        writer.add_episode(episodes[1])
        writer.finalize()
    assert [e.length for e in DatasetReader(root).episodes] == [5, 8]


def test_progress_lists_episode_only_after_its_files(tmp_path, monkeypatch):
    root = tmp_path / "ds"
    from selvla.data import video

    writer = DatasetWriter(root, CONFIG)
    writer.add_episode(make_episode(5, 0))

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(video, "encode_frames", crash)
    with pytest.raises(OSError):
        writer.add_episode(make_episode(5, 1))
    writer.close()
    progress = json.loads((root / layout.PROGRESS_FILE).read_text())
    assert len(progress["episodes"]) == 1


def test_resume_with_other_settings_refuses(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, CONFIG) as writer:
        writer.add_episode(make_episode(5, 0))
    other = WriterConfig(image_size=(SIZE, SIZE), codec="h264-lossless")
    with pytest.raises(DatasetError, match=r"codec: h264 \(now h264-lossless\).*--overwrite"):
        DatasetWriter(root, other)
    with DatasetWriter(root, other, overwrite=True) as writer:
        assert not writer.resumed


def test_finished_dataset_needs_overwrite(tmp_path):
    root = write_dataset(tmp_path / "ds", make_episodes([4]))
    with pytest.raises(DatasetError, match=r"finished dataset.*--overwrite"):
        DatasetWriter(root, CONFIG)
    with DatasetWriter(root, CONFIG, overwrite=True) as writer:
        writer.add_episode(make_episode(7, 3))
        writer.finalize()
    assert [e.length for e in DatasetReader(root).episodes] == [7]


def test_refuses_a_folder_that_is_not_a_dataset(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match="not a dataset; refusing"):
            DatasetWriter(tmp_path, CONFIG, overwrite=overwrite)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_second_writer_is_locked_out(tmp_path):
    with (
        DatasetWriter(tmp_path / "ds", CONFIG),
        pytest.raises(DatasetError, match="another process is writing"),
    ):
        DatasetWriter(tmp_path / "ds", CONFIG)


def test_bad_episodes_are_refused_before_anything_is_written(tmp_path):
    with DatasetWriter(tmp_path / "ds", CONFIG) as writer:
        bad = make_episode(5, 0, size=32)
        with pytest.raises(InvalidValueError, match=r"32×32.*16×16"):
            writer.add_episode(bad)
        missing = make_episode(5, 0)
        del missing.images["thermal"]
        with pytest.raises(InvalidValueError, match=r"lacks views \['thermal'\]"):
            writer.add_episode(missing)
        unlabeled = make_episode(5, 0)
        unlabeled.camera_labels.clear()
        with pytest.raises(InvalidValueError, match=r"camera-label sources \['oracle'\]"):
            writer.add_episode(unlabeled)
        assert writer.episodes == []
        with pytest.raises(DatasetError, match="no episode was committed"):
            writer.finalize()


def test_config_is_validated():
    with pytest.raises(InvalidValueError, match="even height"):
        WriterConfig(image_size=(15, 16))
    WriterConfig(image_size=(15, 16), codec="h264-lossless")
    with pytest.raises(InvalidValueError, match="did you mean 'h264'"):
        WriterConfig(codec="h246")
    with pytest.raises(InvalidValueError, match="data_files_size_in_mb must be positive"):
        WriterConfig(data_files_size_in_mb=0)
    with pytest.raises(InvalidValueError, match="chunks_size must be ≥ 1"):
        WriterConfig(chunks_size=0)


def test_progress_written_before_the_size_limits_existed_resumes(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, CONFIG) as writer:
        writer.add_episode(make_episode(5, 0))
    progress = json.loads((root / layout.PROGRESS_FILE).read_text())
    for name in ("data_files_size_in_mb", "video_files_size_in_mb", "chunks_size"):
        del progress["config"][name]
    (root / layout.PROGRESS_FILE).write_text(json.dumps(progress))
    with DatasetWriter(root, CONFIG) as writer:
        assert writer.resumed
        writer.add_episode(make_episode(6, 1))
        writer.finalize()
    assert [e.length for e in DatasetReader(root).episodes] == [5, 6]
