"""The files on disk follow LeRobotDataset v3.0: paths, info.json, parquet columns and types."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from selvla.core.constants import (
    ACTION,
    FPS,
    OBS_STATE,
    PHASE,
    ROUTED_VIEWS,
    VIEWS,
    camera_label_key,
    image_key,
)
from selvla.data import layout, tables


def test_files_are_where_lerobot_looks(dataset_root):
    for rel in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] + [f"videos/observation.images.{v}/chunk-000/file-000.mp4" for v in VIEWS]:
        assert (dataset_root / rel).is_file(), rel
    assert not (dataset_root / layout.PROGRESS_FILE).exists()
    assert not (dataset_root / layout.STAGING_DIR).exists()


def test_default_limits_keep_a_small_dataset_in_one_file_each(dataset_root):
    info = json.loads((dataset_root / "meta/info.json").read_text())
    assert (info["chunks_size"], info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (
        layout.CHUNKS_SIZE, layout.DATA_FILES_SIZE_IN_MB, layout.VIDEO_FILES_SIZE_IN_MB
    )  # fmt: skip
    assert [p.relative_to(dataset_root).as_posix() for p in dataset_root.glob("data/*/*")] == [
        "data/chunk-000/file-000.parquet"
    ]
    for view in VIEWS:
        assert len(list(dataset_root.glob(f"videos/{image_key(view)}/*/*"))) == 1


def test_pack_files_rolls_over_like_lerobot():
    assert layout.pack_files([], 1, 10) == []
    mb = layout.BYTES_PER_MB
    # 0.4 + 0.4 fit in 1 MB, a third does not; 3 MB alone exceeds the limit and stands alone.
    sizes = [0.4 * mb, 0.4 * mb, 0.4 * mb, 3 * mb, 0.1 * mb]
    assert layout.pack_files(sizes, 1, 10) == [(0, 0), (0, 0), (0, 1), (0, 2), (0, 3)]
    assert layout.pack_files(sizes, 1, 2) == [(0, 0), (0, 0), (0, 1), (1, 0), (1, 1)]
    # A per-file header counts once per file.
    assert layout.pack_files(sizes, 1, 10, per_file=0.3 * mb) == [
        (0, 0), (0, 1), (0, 2), (0, 3), (0, 4)
    ]  # fmt: skip


def test_info_json(dataset_root):
    info = json.loads((dataset_root / "meta/info.json").read_text())
    assert list(info)[:13] == [
        "codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
        "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
        "data_path", "video_path", "features",
    ]  # fmt: skip
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == FPS
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 40, 2)
    assert info["splits"] == {"train": "0:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert (
        info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    features = info["features"]
    camera = features[image_key("thermal")]
    assert camera["dtype"] == "video" and camera["shape"] == [16, 16, 3]
    assert camera["names"] == ["height", "width", "channels"]
    assert camera["info"]["video.codec"] == "h264"
    assert camera["info"]["video.pix_fmt"] == "yuv420p"
    assert camera["info"]["video.fps"] == FPS
    assert features[OBS_STATE] == {
        "dtype": "float32", "shape": [7], "names": layout.JOINT_NAMES
    }  # fmt: skip
    assert features[ACTION]["shape"] == [7]
    assert features[PHASE] == {"dtype": "int64", "shape": [1], "names": None}
    assert features[camera_label_key("oracle")] == {
        "dtype": "float32", "shape": [3], "names": list(ROUTED_VIEWS)
    }  # fmt: skip
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert features[name]["shape"] == [1]


def test_data_parquet_columns_and_types(dataset_root):
    table = pq.read_table(dataset_root / "data/chunk-000/file-000.parquet")
    schema = table.schema
    assert schema.field(OBS_STATE).type == pa.list_(pa.float32(), 7)
    assert schema.field(ACTION).type == pa.list_(pa.float32(), 7)
    assert schema.field(camera_label_key("oracle")).type == pa.list_(pa.float32(), 3)
    assert schema.field(PHASE).type == pa.int64()
    assert schema.field("timestamp").type == pa.float32()
    for name in ("index", "episode_index", "frame_index", "task_index"):
        assert schema.field(name).type == pa.int64()
    assert b"huggingface" in schema.metadata
    assert table.column("index").to_pylist() == list(range(40))
    frame_index = table.column("frame_index").to_numpy()
    assert list(frame_index[:21]) == [*range(20), 0]
    np.testing.assert_allclose(table.column("timestamp").to_numpy(), frame_index / FPS, rtol=1e-6)
    assert table.column("task_index").to_pylist() == [0] * 27 + [1] * 13


def test_episodes_parquet(dataset_root):
    table = pq.read_table(dataset_root / "meta/episodes/chunk-000/file-000.parquet")
    rows = table.to_pylist()
    assert [r["episode_index"] for r in rows] == [0, 1, 2]
    assert [r["length"] for r in rows] == [20, 7, 13]
    assert [r["dataset_from_index"] for r in rows] == [0, 20, 27]
    assert [r["dataset_to_index"] for r in rows] == [20, 27, 40]
    assert rows[2]["tasks"] == ["please do wire selection"]
    assert rows[2][layout.SEED] == 2 and rows[2][layout.TASK_NAME] == "wire_selection"
    key = image_key("wrist")
    assert [r[f"videos/{key}/from_timestamp"] for r in rows] == [0.0, 20 / FPS, 27 / FPS]
    assert [r[f"videos/{key}/to_timestamp"] for r in rows] == [20 / FPS, 27 / FPS, 40 / FPS]
    for column in ("data/chunk_index", "data/file_index", f"videos/{key}/chunk_index",
                   "meta/episodes/chunk_index", "meta/episodes/file_index"):  # fmt: skip
        assert table.column(column).to_pylist() == [0, 0, 0]
    for stat in layout.STAT_NAMES:
        assert f"stats/{OBS_STATE}/{stat}" in table.column_names
        assert f"stats/{key}/{stat}" in table.column_names
    assert np.asarray(rows[0][f"stats/{key}/mean"]).shape == (3, 1, 1)


def test_tasks_parquet_carries_pandas_index(dataset_root):
    table = pq.read_table(dataset_root / "meta/tasks.parquet")
    assert table.column("task_index").to_pylist() == [0, 1]
    assert tables.read_tasks(table) == ["please do battery sorting", "please do wire selection"]
    pandas_meta = json.loads(table.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["task"]
