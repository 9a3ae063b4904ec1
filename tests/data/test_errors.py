"""Broken datasets fail loudly, naming the file and the problem; never a zero-filled sample."""

import json
import shutil

import pytest

from selvla.core.errors import DatasetError
from selvla.data import Dataset, DatasetReader

DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
THERMAL = "videos/observation.images.thermal/chunk-000/file-000.mp4"


@pytest.fixture
def broken(tmp_path, dataset_root):
    """A fresh copy of the shared dataset, without its frame cache, to damage."""
    root = tmp_path / "ds"
    shutil.copytree(dataset_root, root, ignore=shutil.ignore_patterns(".selvla_cache"))
    return root


def load_all(root):
    dataset = Dataset(root, cache_dir=None)
    return [dataset[i] for i in range(len(dataset))]


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset folder"):
        DatasetReader(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match=r"not a LeRobot dataset \(no meta/info.json\)"):
        DatasetReader(tmp_path)


def test_other_codebase_version(broken):
    info = json.loads((broken / "meta/info.json").read_text())
    info["codebase_version"] = "v2.1"
    (broken / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"codebase_version 'v2.1'"):
        DatasetReader(broken)


@pytest.mark.parametrize("rel", [DATA, EPISODES, "meta/tasks.parquet"])
def test_missing_parquet(broken, rel):
    (broken / rel).unlink()
    with pytest.raises(DatasetError, match=f"{rel}: .*missing"):
        load_all(broken)


@pytest.mark.parametrize("rel", [DATA, EPISODES])
def test_truncated_parquet(broken, rel):
    path = broken / rel
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DatasetError, match=f"{rel}: unreadable or truncated parquet"):
        load_all(broken)


def test_missing_video(broken):
    (broken / THERMAL).unlink()
    with pytest.raises(DatasetError, match=f"{THERMAL}: video file is missing"):
        load_all(broken)


def test_truncated_video(broken):
    path = broken / THERMAL
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DatasetError, match=THERMAL):
        load_all(broken)


def test_video_shorter_than_its_episodes(broken, episodes):
    from selvla.data import video
    from selvla.data.layout import CODECS

    video.encode_frames(broken / THERMAL, episodes[0].images["thermal"], 15, CODECS["h264"])
    with pytest.raises(DatasetError, match=f"{THERMAL}: holds 20 frames.*truncated"):
        load_all(broken)


def test_mismatched_frame_counts(broken):
    info = json.loads((broken / "meta/info.json").read_text())
    info["total_frames"] = 41
    (broken / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"40 frame rows, but info.json total_frames is 41"):
        load_all(broken)


def test_episode_length_disagrees_with_video_span(broken):
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(broken / EPISODES)
    key = "videos/observation.images.thermal/to_timestamp"
    spans = table.column(key).to_pylist()
    spans[0] += 1 / 15
    table = table.set_column(table.column_names.index(key), key, pa.array(spans))
    pq.write_table(table, broken / EPISODES)
    with pytest.raises(DatasetError, match=r"episode 0 spans 21 video frames.*has 20 data rows"):
        load_all(broken)


def test_unfinished_collection(broken):
    (broken / ".selvla_progress.json").write_text("{}")
    with pytest.raises(DatasetError, match="collection is unfinished"):
        DatasetReader(broken)
