"""The LeRobotDataset v3.0 layout on disk: paths, `meta/info.json` and feature descriptions.

Owns every file name and info.json key, so that the writer, the reader and `add_label_source`
agree on one layout and it stays the one LeRobot writes and reads. Knows nothing of the simulator,
of torch or of models.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from selvla.core.constants import (
    ACTION,
    ACTION_DIM,
    EPISODE_INDEX,
    FRAME_INDEX,
    INDEX,
    OBS_PRIVILEGED,
    OBS_STATE,
    PHASE,
    ROUTED_VIEWS,
    STATE_DIM,
    TASK_INDEX,
    TIMESTAMP,
    camera_label_key,
    image_key,
)
from selvla.core.errors import InvalidValueError, check_name

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "selvla_sim_6dof"

CHUNKS_SIZE = 1000
"""LeRobot's default maximum number of files per chunk folder."""
DATA_FILES_SIZE_IN_MB = 100
"""LeRobot's default size limit of one data parquet file."""
VIDEO_FILES_SIZE_IN_MB = 500
"""LeRobot's default size limit of one MP4 file (per camera)."""
BYTES_PER_MB = 1024 * 1024
"""LeRobot counts file sizes in MiB."""

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
COLLECTION_PATH = "meta/selvla_collection.json"
"""SelVLA's own record of the collection plan that made the dataset (LeRobot ignores it)."""
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
EPISODES_PATH = EPISODES_DIR + "/" + CHUNK_FILE + ".parquet"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"

PROGRESS_FILE = ".selvla_progress.json"
"""Present while a collection is running or was interrupted; a dataset with it is unfinished."""
STAGING_DIR = ".selvla_staging"
"""Per-episode files committed during collection, merged into the layout at finalisation."""
CACHE_DIR = ".selvla_cache"
"""Decoded frame caches (memory-mapped .npy), keyed by video file size and mtime."""

SEED = "seed"
"""Extra episodes column (not a LeRobot feature): the expert seed that produced the episode."""
TASK_NAME = "task_name"
"""Extra episodes column: the short task name (`battery_sorting`), beside LeRobot's prompt list."""

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
"""The quantiles LeRobot v3.0 stores: q01, q10, q50, q90, q99."""


def quantile_name(q: float) -> str:
    return f"q{round(q * 100):02d}"


STAT_NAMES = ("min", "max", "mean", "std", "count", *map(quantile_name, QUANTILES))

DEFAULT_FEATURES = {
    TIMESTAMP: {"dtype": "float32", "shape": [1], "names": None},
    FRAME_INDEX: {"dtype": "int64", "shape": [1], "names": None},
    EPISODE_INDEX: {"dtype": "int64", "shape": [1], "names": None},
    INDEX: {"dtype": "int64", "shape": [1], "names": None},
    TASK_INDEX: {"dtype": "int64", "shape": [1], "names": None},
}
"""The bookkeeping columns every LeRobot data file carries."""

JOINT_NAMES = [f"joint_{i}" for i in range(1, STATE_DIM)] + ["gripper"]


@dataclass(frozen=True)
class VideoCodec:
    """How camera frames are encoded. `lossless` codecs decode to the exact recorded pixels."""

    name: str
    encoder: str
    pix_fmt: str
    options: tuple[tuple[str, str], ...]
    info_codec: str
    lossless: bool


# bf=0: no B-frames, so pts == dts and per-episode segments concatenate by packet copy.
CODECS = {
    "h264": VideoCodec(
        "h264", "libx264", "yuv420p", (("crf", "18"), ("bf", "0"), ("g", "15")), "h264", False
    ),
    "av1": VideoCodec("av1", "libsvtav1", "yuv420p", (("crf", "30"), ("g", "15")), "av1", False),
    "h264-lossless": VideoCodec(
        "h264-lossless", "libx264rgb", "rgb24", (("qp", "0"), ("bf", "0")), "h264", True
    ),
}
"""h264 (default): yuv420p, the format every LeRobot decoder reads, ~1 grey level mean error.
av1: LeRobot's own default codec. h264-lossless: RGB H.264 at qp 0, bit-exact, ~5× larger."""


def video_feature(shape: tuple[int, int, int], fps: int, codec: VideoCodec) -> dict[str, Any]:
    height, width, channels = shape
    return {
        "dtype": "video",
        "shape": [height, width, channels],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": height,
            "video.width": width,
            "video.codec": codec.info_codec,
            "video.pix_fmt": codec.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": fps,
            "video.channels": channels,
            "has_audio": False,
        },
    }


def label_feature() -> dict[str, Any]:
    return {"dtype": "float32", "shape": [len(ROUTED_VIEWS)], "names": list(ROUTED_VIEWS)}


PRIVILEGED_NAME = "privileged_signal"
"""The name of `observation.privileged`'s one entry: the hidden variable as sensed at each frame
(`Task.privileged_signal`). Collections before 2026-12-23 recorded the episode's bit under
"hidden_value" instead, which the skill ceiling no longer reads."""


def privileged_feature() -> dict[str, Any]:
    """`observation.privileged`: the simulator's hidden variable, for the skill ceiling only."""
    return {"dtype": "float32", "shape": [1], "names": [PRIVILEGED_NAME]}


def build_features(
    views: dict[str, tuple[int, int, int]],
    label_sources: tuple[str, ...],
    fps: int,
    codec: VideoCodec,
    privileged: bool = False,
) -> dict[str, dict[str, Any]]:
    """info.json `features`: cameras, state, the privileged hidden variable (when `privileged`),
    action, phase, camera labels, bookkeeping columns."""
    features: dict[str, dict[str, Any]] = {
        image_key(view): video_feature(shape, fps, codec) for view, shape in views.items()
    }
    features[OBS_STATE] = {"dtype": "float32", "shape": [STATE_DIM], "names": JOINT_NAMES}
    if privileged:
        features[OBS_PRIVILEGED] = privileged_feature()
    features[ACTION] = {"dtype": "float32", "shape": [ACTION_DIM], "names": JOINT_NAMES}
    features[PHASE] = {"dtype": "int64", "shape": [1], "names": None}
    for source in label_sources:
        features[camera_label_key(source)] = label_feature()
    features.update(DEFAULT_FEATURES)
    return features


def build_info(
    features: dict[str, dict[str, Any]],
    fps: int,
    total_episodes: int,
    total_frames: int,
    total_tasks: int,
    chunks_size: int = CHUNKS_SIZE,
    data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
    video_files_size_in_mb: float = VIDEO_FILES_SIZE_IN_MB,
) -> dict[str, Any]:
    """The whole `meta/info.json`, keys in LeRobot's order."""
    has_video = any(ft["dtype"] == "video" for ft in features.values())
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": total_episodes,
        "total_frames": total_frames,
        "total_tasks": total_tasks,
        "chunks_size": chunks_size,
        "data_files_size_in_mb": data_files_size_in_mb,
        "video_files_size_in_mb": video_files_size_in_mb,
        "fps": fps,
        "splits": {"train": f"0:{total_episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if has_video else None,
        "features": features,
    }


def data_path(root: Path, chunk_index: int = 0, file_index: int = 0) -> Path:
    return root / DATA_PATH.format(chunk_index=chunk_index, file_index=file_index)


def episodes_path(root: Path, chunk_index: int = 0, file_index: int = 0) -> Path:
    return root / EPISODES_PATH.format(chunk_index=chunk_index, file_index=file_index)


def video_path(root: Path, video_key: str, chunk_index: int = 0, file_index: int = 0) -> Path:
    return root / VIDEO_PATH.format(
        video_key=video_key, chunk_index=chunk_index, file_index=file_index
    )


def pack_files(
    sizes: Sequence[float], limit_in_mb: float, chunks_size: int, per_file: float = 0
) -> list[tuple[int, int]]:
    """(chunk_index, file_index) of consecutive parts of `sizes` bytes, as LeRobot rolls over.

    A part starts a new file when it would take the current one past `limit_in_mb`, counting
    `per_file` bytes (a header) once per file; a part larger than the limit gets a file of its
    own. File indices count up within a chunk folder; after `chunks_size` files the next file is
    file 0 of the next chunk.
    """
    limit = limit_in_mb * BYTES_PER_MB
    placed: list[tuple[int, int]] = []
    number, used = 0, per_file
    for size in sizes:
        if placed and used + size > limit:
            number, used = number + 1, per_file
        placed.append(divmod(number, chunks_size))
        used += size
    return placed


def check_codec(name: str) -> VideoCodec:
    return CODECS[check_name("video codec", name, CODECS)]


def check_image_shape(view: str, shape: tuple[int, ...], codec: VideoCodec) -> None:
    if len(shape) != 3 or shape[2] != 3:
        raise InvalidValueError(f"view {view!r}: expected frames of shape [H, W, 3], got {shape}")
    if codec.pix_fmt == "yuv420p" and (shape[0] % 2 or shape[1] % 2):
        raise InvalidValueError(
            f"view {view!r}: codec {codec.name!r} (yuv420p) needs even height and width, "
            f"got {shape[0]}×{shape[1]}; use --codec h264-lossless"
        )
