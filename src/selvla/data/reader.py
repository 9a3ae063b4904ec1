"""Reading a LeRobotDataset v3.0 folder: metadata, per-episode columns and camera frames.

Checks what it reads and raises `DatasetError` naming the file and the problem: not a dataset, an
unfinished collection, a missing or truncated parquet or video file, frame counts that disagree.
Never fills a missing value with zeros. Knows nothing of torch or models; the torch `Dataset`
and the labeling part build on it.
"""

import io
import json
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from selvla.core.constants import (
    CAMERA_LABEL_PREFIX,
    EPISODE_INDEX,
    INDEX,
    OBS_IMAGE_PREFIX,
    OBS_PRIVILEGED,
    image_key,
)
from selvla.core.errors import DatasetError, check_name
from selvla.data import frame_cache, layout, stats, tables


@dataclass(frozen=True)
class EpisodeInfo:
    """One row of meta/episodes, the fields SelVLA uses.

    `task_name` is SelVLA's short name when the dataset has one, else the prompt.
    `video_spans` maps a camera feature to (chunk_index, file_index, from_timestamp, to_timestamp).
    """

    index: int
    prompt: str
    task_name: str
    length: int
    seed: int
    dataset_from_index: int
    dataset_to_index: int
    data_file: tuple[int, int]
    video_spans: dict[str, tables.VideoSpan]


@dataclass(frozen=True)
class ViewFrames:
    """One view's frames for every dataset row, left in the arrays of its video files.

    Row r shows `files[file_of_row[r]][frame_of_row[r]]`. Each file's array is memory-mapped from
    the frame cache when there is one; files are never joined into one array, which would load
    every frame into memory.

    Attributes:
        files: uint8[F_i, H, W, 3] per video file, in (chunk_index, file_index) order.
        file_of_row: int64[N] position in `files` of each row's frame.
        frame_of_row: int64[N] index of each row's frame within its file.
    """

    files: tuple[np.ndarray, ...]
    file_of_row: np.ndarray
    frame_of_row: np.ndarray

    @property
    def frame_shape(self) -> tuple[int, ...]:
        return tuple(self.files[0].shape[1:])

    def frame(self, row: int) -> np.ndarray:
        """uint8[H, W, 3] frame of dataset row `row` (a read-only view when memory-mapped)."""
        return self.files[self.file_of_row[row]][self.frame_of_row[row]]


class DatasetReader:
    """Per-episode access to a dataset folder. Cheap to open: data and videos load on first use.

    Args:
        path: the dataset root (holding meta/info.json).
        cache_dir: where decoded frames are cached; "auto" = `<path>/.selvla_cache`, None = keep
            decoded frames in memory only.
    """

    def __init__(self, path: str | os.PathLike[str], cache_dir: str | Path | None = "auto"):
        self.root = Path(path)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: no such dataset folder")
        if (self.root / layout.PROGRESS_FILE).exists():
            raise DatasetError(
                f"{self.root / layout.PROGRESS_FILE}: this dataset's collection is unfinished; "
                "rerun `selvla collect` with the same arguments to resume it, or --overwrite"
            )
        info_path = self.root / layout.INFO_PATH
        if not info_path.is_file():
            raise DatasetError(f"{self.root}: not a LeRobot dataset (no {layout.INFO_PATH})")
        self.info = _read_json(info_path)
        version = self.info.get("codebase_version")
        if version != layout.CODEBASE_VERSION:
            raise DatasetError(
                f"{info_path}: codebase_version {version!r}; this reader reads "
                f"{layout.CODEBASE_VERSION!r} (convert older datasets with LeRobot first)"
            )
        self.features: dict[str, dict[str, Any]] = self.info["features"]
        self.fps = int(self.info["fps"])
        if cache_dir == "auto":
            cache_dir = self.root / layout.CACHE_DIR
        self.cache_dir: Path | None = Path(cache_dir) if cache_dir is not None else None
        self._frames: dict[Path, np.ndarray] = {}
        self._view_frames: dict[str, ViewFrames] = {}
        self._check_totals()

    # -- metadata ------------------------------------------------------------------------------

    @property
    def views(self) -> tuple[str, ...]:
        """Camera views, in feature order."""
        return tuple(
            key.removeprefix(OBS_IMAGE_PREFIX)
            for key, ft in self.features.items()
            if key.startswith(OBS_IMAGE_PREFIX) and ft["dtype"] in ("video", "image")
        )

    @property
    def label_sources(self) -> tuple[str, ...]:
        """Camera-label sources present (`annotation.cameras.<source>`)."""
        return tuple(
            key.removeprefix(CAMERA_LABEL_PREFIX)
            for key in self.features
            if key.startswith(CAMERA_LABEL_PREFIX)
        )

    @property
    def has_privileged(self) -> bool:
        """Whether the frames carry `observation.privileged` as the skill ceiling reads it: the
        hidden variable as sensed at each frame (`layout.PRIVILEGED_NAME`). Collections from
        before the skill-ceiling preset lack the feature; those from before the per-frame
        signal (`privileged_outdated`) recorded the episode's bit and count as lacking it."""
        return OBS_PRIVILEGED in self.features and not self.privileged_outdated

    @property
    def privileged_outdated(self) -> bool:
        """Whether `observation.privileged` holds the episode's bit of older collections."""
        feature = self.features.get(OBS_PRIVILEGED)
        return feature is not None and feature.get("names") != [layout.PRIVILEGED_NAME]

    @property
    def num_frames(self) -> int:
        return int(self.info["total_frames"])

    @cached_property
    def tasks(self) -> list[str]:
        """Prompts by task_index."""
        path = self.root / layout.TASKS_PATH
        try:
            return tables.read_tasks(_read_parquet(path))
        except KeyError as error:
            raise DatasetError(f"{path}: not a tasks table ({error})") from error

    @cached_property
    def stats(self) -> dict[str, dict[str, np.ndarray]]:
        """meta/stats.json as feature → stat → array (LeRobot's stats dict)."""
        return stats.from_json(_read_json(self.root / layout.STATS_PATH))

    @cached_property
    def collection(self) -> dict[str, Any] | None:
        """The plan `selvla collect` recorded, or None for a dataset written elsewhere."""
        path = self.root / layout.COLLECTION_PATH
        return _read_json(path) if path.is_file() else None

    @cached_property
    def episodes(self) -> list[EpisodeInfo]:
        table = self.episodes_table(with_stats=False)
        rows = table.to_pylist()
        result = []
        for row in rows:
            spans = {}
            for view in self.views:
                key = image_key(view)
                if self.features[key]["dtype"] == "video":
                    spans[key] = tuple(row[f"videos/{key}/{c}"] for c in VIDEO_COLUMNS)
            prompt = row["tasks"][0] if row["tasks"] else ""
            result.append(
                EpisodeInfo(
                    index=int(row[EPISODE_INDEX]),
                    prompt=prompt,
                    task_name=row.get(layout.TASK_NAME) or prompt,
                    length=int(row["length"]),
                    seed=int(row[layout.SEED]) if row.get(layout.SEED) is not None else -1,
                    dataset_from_index=int(row["dataset_from_index"]),
                    dataset_to_index=int(row["dataset_to_index"]),
                    data_file=(int(row["data/chunk_index"]), int(row["data/file_index"])),
                    video_spans=spans,  # type: ignore[arg-type]
                )
            )
        result.sort(key=lambda e: e.index)
        if [e.index for e in result] != list(range(len(result))):
            raise DatasetError(f"{self.root / layout.EPISODES_DIR}: episode indices not 0..N-1")
        for e in result:
            if e.dataset_to_index - e.dataset_from_index != e.length:
                raise DatasetError(
                    f"{self.root / layout.EPISODES_DIR}: episode {e.index} has length {e.length} "
                    f"but rows {e.dataset_from_index}..{e.dataset_to_index}"
                )
        return result

    def episodes_table(self, with_stats: bool = True) -> pa.Table:
        """All meta/episodes files as one table (optionally without the stats/ columns)."""
        paths = sorted((self.root / layout.EPISODES_DIR).glob("chunk-*/file-*.parquet"))
        if not paths:
            raise DatasetError(f"{layout.episodes_path(self.root)}: episodes file is missing")
        parts = []
        for path in paths:
            table = _read_parquet(path)
            if not with_stats:
                table = table.select([c for c in table.column_names if not c.startswith("stats/")])
            parts.append(table)
        return pa.concat_tables(parts, promote_options="default")

    # -- frame data ----------------------------------------------------------------------------

    @cached_property
    def data(self) -> pa.Table:
        """Every data file as one table, rows in `index` order."""
        files = sorted({e.data_file for e in self.episodes})
        parts = []
        for chunk, file in files:
            path = layout.data_path(self.root, chunk, file)
            if not path.is_file():
                raise DatasetError(f"{path}: data file is missing")
            parts.append(_read_parquet(path))
        table = pa.concat_tables(parts, promote_options="default")
        if table.num_rows != self.num_frames:
            raise DatasetError(
                f"{self.root / layout.DATA_PATH.split('/')[0]}: {table.num_rows} frame rows, "
                f"but info.json total_frames is {self.num_frames}"
            )
        index = table.column(INDEX).to_numpy()
        if not np.array_equal(index, np.arange(len(index))):
            table = table.take(pa.array(np.argsort(index, kind="stable")))
        return table

    def column(self, key: str, episode_index: int | None = None) -> np.ndarray:
        """A data column as numpy ([N] or [N, D]); only the rows of one episode if given."""
        check_name("column", key, self.data.column_names)
        values = column_to_numpy(self.data.column(key))
        if episode_index is None:
            return values
        episode = self.episode(episode_index)
        return values[episode.dataset_from_index : episode.dataset_to_index]

    def episode(self, episode_index: int) -> EpisodeInfo:
        if not 0 <= episode_index < len(self.episodes):
            raise DatasetError(
                f"{self.root}: no episode {episode_index} (episodes 0..{len(self.episodes) - 1})"
            )
        return self.episodes[episode_index]

    def frames(self, episode_index: int, view: str) -> np.ndarray:
        """uint8[T, H, W, 3] frames of one episode and view (a copy out of the cache)."""
        frames = self.view_frames(view)
        episode = self.episode(episode_index)
        rows = slice(episode.dataset_from_index, episode.dataset_to_index)
        file = frames.files[frames.file_of_row[episode.dataset_from_index]]  # one per episode
        return file[frames.frame_of_row[rows]]

    def view_frames(self, view: str) -> ViewFrames:
        """A view's frames for every row, as the torch loader indexes them per sample."""
        check_name("view", view, self.views)
        if view not in self._view_frames:
            self._view_frames[view] = self._build_view_frames(view)
        return self._view_frames[view]

    def _build_view_frames(self, view: str) -> ViewFrames:
        key = image_key(view)
        if self.features[key]["dtype"] == "image":
            frames = self._image_column(key)
            every = np.arange(len(frames))
            return ViewFrames((frames,), np.zeros_like(every), every)
        files = self._video_files(key)
        position = {chunk_file: i for i, chunk_file in enumerate(files)}
        arrays = []
        for chunk, file in files:
            path = layout.video_path(self.root, key, chunk, file)
            arrays.append(self._video(path))
            self._check_video(path, arrays[-1], key, (chunk, file))
        file_of_row = np.empty(self.num_frames, dtype=np.int64)
        frame_of_row = np.empty(self.num_frames, dtype=np.int64)
        for e in self.episodes:
            chunk, file, start, _ = e.video_spans[key]
            rows = slice(e.dataset_from_index, e.dataset_to_index)
            file_of_row[rows] = position[(chunk, file)]
            frame_of_row[rows] = round(start * self.fps) + np.arange(e.length)
        return ViewFrames(tuple(arrays), file_of_row, frame_of_row)

    def _video_files(self, key: str) -> list[tuple[int, int]]:
        """(chunk, file) of every video file of feature `key` the episodes reference, sorted."""
        return sorted({e.video_spans[key][:2] for e in self.episodes})

    def video_files(self) -> list[Path]:
        """Every video file the episodes reference, view by view in feature order."""
        return [
            layout.video_path(self.root, key, chunk, file)
            for key in map(image_key, self.views)
            if self.features[key]["dtype"] == "video"
            for chunk, file in self._video_files(key)
        ]

    # -- checks --------------------------------------------------------------------------------

    def _check_totals(self) -> None:
        for key in ("total_episodes", "total_frames", "fps", "features"):
            if key not in self.info:
                raise DatasetError(f"{self.root / layout.INFO_PATH}: lacks key {key!r}")

    def _check_video(self, path: Path, frames: np.ndarray, key: str, file: tuple[int, int]) -> None:
        shape = list(self.features[key]["shape"])
        if list(frames.shape[1:]) != shape:
            raise DatasetError(
                f"{path}: frames are {list(frames.shape[1:])}, info.json says {shape}"
            )
        for e in self.episodes:
            chunk, file_index, start, end = e.video_spans[key]
            if (chunk, file_index) != file:
                continue
            first, last = round(start * self.fps), round(end * self.fps)
            if last - first != e.length:
                raise DatasetError(
                    f"{path}: episode {e.index} spans {last - first} video frames "
                    f"({start:.3f}s..{end:.3f}s) but has {e.length} data rows"
                )
            if last > len(frames):
                raise DatasetError(
                    f"{path}: holds {len(frames)} frames but episode {e.index} needs frames "
                    f"{first}..{last}; the video is truncated"
                )

    def _video(self, path: Path) -> np.ndarray:
        if path not in self._frames:
            self._frames[path] = frame_cache.load_frames(path, self.fps, self.root, self.cache_dir)
        return self._frames[path]

    def _image_column(self, key: str) -> np.ndarray:
        """Image features (PNG bytes in the data parquet, LeRobot's `image` dtype), decoded."""
        from PIL import Image

        cells = self.data.column(key).to_pylist()
        try:
            return np.stack(
                [np.asarray(Image.open(io.BytesIO(c["bytes"])).convert("RGB")) for c in cells]
            )
        except (OSError, TypeError, KeyError) as error:
            raise DatasetError(
                f"{self.root}: image feature {key!r} undecodable ({error})"
            ) from error


VIDEO_COLUMNS = ("chunk_index", "file_index", "from_timestamp", "to_timestamp")


def column_to_numpy(array: pa.ChunkedArray) -> np.ndarray:
    """A (fixed-size) list column as [N, D], a scalar column as [N]."""
    combined = array.combine_chunks()
    if pa.types.is_fixed_size_list(combined.type):
        width = combined.type.list_size
        return combined.flatten().to_numpy(zero_copy_only=False).reshape(-1, width)
    if pa.types.is_list(combined.type) or pa.types.is_large_list(combined.type):
        return np.asarray(combined.to_pylist())
    return combined.to_numpy(zero_copy_only=False)


def _read_parquet(path: Path) -> pa.Table:
    if not path.is_file():
        raise DatasetError(f"{path}: parquet file is missing")
    try:
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as error:
        raise DatasetError(f"{path}: unreadable or truncated parquet file ({error})") from error


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise DatasetError(f"{path}: file is missing")
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise DatasetError(f"{path}: unreadable JSON ({error})") from error
