"""Writing a LeRobotDataset v3.0 safely: per-episode commits, resume, one atomic finalisation.

While a dataset is being written its folder holds a progress file and a staging folder. Each
`add_episode` encodes the episode's videos and arrays into staging files (each written atomically)
and only then records the episode in the progress file (atomically): an episode is committed
exactly when the progress file lists it, so a crash loses at most the episode being written.
`finalize` joins the staged episodes into the v3.0 files (videos by packet copy, never
re-encoded), writes `meta/info.json` last and then removes the progress file and staging. A reader
refuses a folder with a progress file, so an interrupted write never loads silently wrong.
Consecutive episodes share a data file, and per camera a video file, until the next would take it
past the config's size limit; then the writer rolls over to the next file, and after
`chunks_size` files to the next chunk folder, as LeRobot does.

`observation.privileged` (the simulator's hidden variable, for the skill ceiling only) is a
feature exactly when every episode carries it (`Episode.privileged`); a dataset whose episodes
lack it, or only some of them (an older collection resumed), is written without it.

Knows nothing of the simulator (it takes `selvla.core.episode.Episode`) or of torch.
"""

import fcntl
import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from itertools import accumulate, pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from selvla.core import atomic
from selvla.core.constants import (
    ACTION,
    EPISODE_INDEX,
    FPS,
    FRAME_INDEX,
    INDEX,
    OBS_PRIVILEGED,
    OBS_STATE,
    PHASE,
    TASK_INDEX,
    TIMESTAMP,
    VIEWS,
    camera_label_key,
    image_key,
)
from selvla.core.episode import Episode
from selvla.core.errors import DatasetError, InvalidValueError
from selvla.data import layout, stats, tables, video

STAGED_ARRAYS = ("state", "action", "phase")
STAGED_PRIVILEGED = "privileged"
"""Staged only when the episode carries it (`Episode.privileged`)."""
LOCK_FILE = ".selvla_lock"


@dataclass(frozen=True)
class WriterConfig:
    """What every episode of one dataset shares.

    Attributes:
        views: camera views recorded, in feature order.
        image_size: (height, width) of every view.
        label_sources: camera-label sources every episode carries (`annotation.cameras.<source>`).
        fps: recording rate in Hz.
        codec: a name in `layout.CODECS`.
        data_files_size_in_mb: a data parquet file takes consecutive episodes up to this size
            (MiB); an episode larger than it gets a file of its own.
        video_files_size_in_mb: the same for each camera's MP4 files.
        chunks_size: files per chunk folder before the next chunk starts.
    """

    views: tuple[str, ...] = VIEWS
    image_size: tuple[int, int] = (64, 64)
    label_sources: tuple[str, ...] = ("oracle",)
    fps: int = FPS
    codec: str = "h264"
    data_files_size_in_mb: float = layout.DATA_FILES_SIZE_IN_MB
    video_files_size_in_mb: float = layout.VIDEO_FILES_SIZE_IN_MB
    chunks_size: int = layout.CHUNKS_SIZE

    def __post_init__(self) -> None:
        object.__setattr__(self, "views", tuple(self.views))
        object.__setattr__(self, "image_size", tuple(int(s) for s in self.image_size))
        object.__setattr__(self, "label_sources", tuple(self.label_sources))
        if not self.views or len(set(self.views)) != len(self.views):
            raise InvalidValueError(f"views must be distinct and non-empty, got {self.views}")
        if len(self.image_size) != 2 or min(self.image_size) < 8:
            raise InvalidValueError(
                f"image_size must be (height, width) ≥ 8, got {self.image_size}"
            )
        if self.fps <= 0:
            raise InvalidValueError(f"fps must be positive, got {self.fps}")
        for name in ("data_files_size_in_mb", "video_files_size_in_mb"):
            if not getattr(self, name) > 0:
                raise InvalidValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.chunks_size < 1:
            raise InvalidValueError(f"chunks_size must be ≥ 1, got {self.chunks_size}")
        codec = layout.check_codec(self.codec)
        for view in self.views:
            layout.check_image_shape(view, (*self.image_size, 3), codec)

    def to_json(self) -> dict[str, Any]:
        return {key: list(v) if isinstance(v, tuple) else v for key, v in asdict(self).items()}

    @classmethod
    def from_json(cls, content: dict[str, Any]) -> "WriterConfig":
        return cls(**content)


@dataclass
class EpisodeRecord:
    """A committed episode as the progress file lists it."""

    episode_index: int
    task_name: str
    prompt: str
    seed: int
    length: int
    image_stats: dict[str, dict[str, Any]] = field(default_factory=dict)


class DatasetWriter:
    """Writes episodes into `root`; use as a context manager or call `close()`.

    `DatasetWriter(root, config)` starts a new dataset, resumes an unfinished one written with the
    same config, or refuses with a message saying what to do. `overwrite=True` replaces an
    existing dataset (only a folder that is a dataset, an unfinished one or empty).
    """

    def __init__(self, root: str | os.PathLike[str], config: WriterConfig, overwrite: bool = False):
        self.root = Path(root)
        self.config = config
        self._codec = layout.check_codec(config.codec)
        self._prepare(overwrite)
        self._lock_fd: int | None = self._lock()
        progress = self._read_progress()
        if progress is None:
            self.episodes: list[EpisodeRecord] = []
            self.state: dict[str, Any] = {}
            self._write_progress()
        else:
            self._check_resumable(progress)
            self.episodes = [EpisodeRecord(**e) for e in progress["episodes"]]
            self.state = progress.get("state", {})
            self._drop_uncommitted()

    @property
    def progress_path(self) -> Path:
        return self.root / layout.PROGRESS_FILE

    @property
    def staging(self) -> Path:
        return self.root / layout.STAGING_DIR

    @property
    def resumed(self) -> bool:
        return bool(self.episodes)

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    # -- committing episodes -------------------------------------------------------------------

    def add_episode(self, episode: Episode) -> int:
        """Stage and commit one episode; returns its episode_index."""
        self._check_episode(episode)
        index = len(self.episodes)
        stem = self.staging / f"episode-{index:06d}"
        arrays = {name: getattr(episode, name) for name in STAGED_ARRAYS}
        arrays |= {f"labels.{s}": episode.camera_labels[s] for s in self.config.label_sources}
        if episode.privileged is not None:
            arrays[STAGED_PRIVILEGED] = episode.privileged
        with atomic.atomic_path(stem.with_suffix(".npz")) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
        image_stats = {}
        for view in self.config.views:
            frames = episode.images[view]
            video.encode_frames(self._segment(index, view), frames, self.config.fps, self._codec)
            image_stats[image_key(view)] = stats.to_json({"s": stats.image_stats(frames)})["s"]
        record = EpisodeRecord(
            index, episode.task, episode.prompt, int(episode.seed), len(episode), image_stats
        )
        self.episodes.append(record)
        self._write_progress()
        return index

    def save_state(self, state: dict[str, Any]) -> None:
        """Store the caller's JSON-able bookkeeping (e.g. seeds tried) in the progress file."""
        self.state = state
        self._write_progress()

    # -- finalising ----------------------------------------------------------------------------

    def finalize(self, collection: dict[str, Any] | None = None) -> Path:
        """Join the committed episodes into the v3.0 files; returns the dataset root.

        `collection` (JSON-able, e.g. the collect command's plan) is kept in
        `meta/selvla_collection.json` so a rerun can tell that the dataset is already complete.
        """
        if not self.episodes:
            raise DatasetError(f"{self.root}: no episode was committed; nothing to finalise")
        root, config = self.root, self.config
        staged = [self._load_staged(r.episode_index) for r in self.episodes]
        tasks = list(dict.fromkeys(r.prompt for r in self.episodes))
        privileged = all(STAGED_PRIVILEGED in s for s in staged)
        features = layout.build_features(
            {v: (*config.image_size, 3) for v in config.views},
            config.label_sources,
            config.fps,
            self._codec,
            privileged=privileged,
        )
        columns = self._data_columns(staged, tasks, privileged)
        data_files = self._write_data(tables.data_table(columns, features))
        videos = {image_key(view): self._write_videos(view) for view in config.views}

        per_episode = self._episode_stats(columns, staged)
        episodes_table = tables.episodes_table(self.episodes, data_files, videos, per_episode)
        with atomic.atomic_path(layout.episodes_path(root)) as tmp:
            pq.write_table(episodes_table, tmp)
        with atomic.atomic_path(root / layout.TASKS_PATH) as tmp:
            pq.write_table(tables.tasks_table(tasks), tmp)
        dataset_stats = {
            key: stats.numeric_stats(values)
            for key, values in columns.items()
            if key in features and features[key]["dtype"] != "video"
        }
        for view in config.views:
            key = image_key(view)
            dataset_stats[key] = stats.aggregate([s[key] for s in per_episode])
        atomic.write_json(root / layout.STATS_PATH, stats.to_json(dataset_stats))
        if collection is not None:
            atomic.write_json(root / layout.COLLECTION_PATH, collection)
        total_frames = int(sum(r.length for r in self.episodes))
        info = layout.build_info(
            features,
            config.fps,
            len(self.episodes),
            total_frames,
            len(tasks),
            config.chunks_size,
            config.data_files_size_in_mb,
            config.video_files_size_in_mb,
        )
        atomic.write_json(root / layout.INFO_PATH, info)
        # info.json is in place: only now is the dataset finished.
        self.progress_path.unlink()
        shutil.rmtree(self.staging, ignore_errors=True)
        self.close()
        (root / LOCK_FILE).unlink(missing_ok=True)
        return root

    def _write_data(self, table: pa.Table) -> list[tuple[int, int]]:
        """Write the frame rows into data files; returns each episode's (chunk, file) index.

        An episode's size is that of its rows written as a parquet file on their own, less the
        schema and metadata that a file holds once; rows joined compress no worse than apart.
        """
        bounds = [0, *accumulate(r.length for r in self.episodes)]
        per_file = parquet_size(table.slice(0, 0))
        sizes = [parquet_size(table.slice(a, b - a)) - per_file for a, b in pairwise(bounds)]
        placed = layout.pack_files(
            sizes, self.config.data_files_size_in_mb, self.config.chunks_size, per_file
        )
        for (chunk, file), members in file_members(placed).items():
            rows = table.slice(bounds[members[0]], bounds[members[-1] + 1] - bounds[members[0]])
            with atomic.atomic_path(layout.data_path(self.root, chunk, file)) as tmp:
                pq.write_table(rows, tmp)
        return placed

    def _write_videos(self, view: str) -> list[tables.VideoSpan]:
        """Join a view's staged segments into video files; returns each episode's span.

        The staged segment sizes bound the joined file's (one header instead of several).
        """
        key, fps = image_key(view), self.config.fps
        segments = [self._segment(r.episode_index, view) for r in self.episodes]
        placed = layout.pack_files(
            [s.stat().st_size for s in segments],
            self.config.video_files_size_in_mb,
            self.config.chunks_size,
        )
        spans: list[tables.VideoSpan] = []
        for (chunk, file), members in file_members(placed).items():
            path = layout.video_path(self.root, key, chunk, file)
            joined = video.concatenate([segments[i] for i in members], path, fps)
            for i, (start, end) in zip(members, joined, strict=True):
                if round((end - start) * fps) != self.episodes[i].length:
                    raise DatasetError(f"{segments[i]}: staged {view!r} video lost frames")
                spans.append((chunk, file, start, end))
        return spans

    # -- internals -----------------------------------------------------------------------------

    def _prepare(self, overwrite: bool) -> None:
        root = self.root
        if root.exists() and not root.is_dir():
            raise DatasetError(f"{root}: exists and is not a folder")
        finished = (root / layout.INFO_PATH).is_file() and not (
            root / layout.PROGRESS_FILE
        ).exists()
        ours = (root / layout.INFO_PATH).is_file() or (root / layout.PROGRESS_FILE).is_file()
        if root.is_dir() and any(root.iterdir()) and not ours:
            raise DatasetError(
                f"{root}: folder exists and is not a dataset; refusing to write into it "
                "(choose an empty or new folder)"
            )
        if overwrite and root.is_dir():
            shutil.rmtree(root)
        elif finished:
            raise DatasetError(
                f"{root}: a finished dataset is already there; pass --overwrite to replace it"
            )
        root.mkdir(parents=True, exist_ok=True)

    def _lock(self) -> int:
        fd = os.open(self.root / LOCK_FILE, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DatasetError(
                f"{self.root / LOCK_FILE}: another process is writing this dataset"
            ) from None
        return fd

    def _read_progress(self) -> dict[str, Any] | None:
        if not self.progress_path.exists():
            return None
        try:
            return json.loads(self.progress_path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise DatasetError(
                f"{self.progress_path}: unreadable progress file ({error}); "
                "pass --overwrite to start again"
            ) from error

    def _write_progress(self) -> None:
        atomic.write_json(
            self.progress_path,
            {
                "config": self.config.to_json(),
                "episodes": [asdict(r) for r in self.episodes],
                "state": self.state,
            },
        )

    def _check_resumable(self, progress: dict[str, Any]) -> None:
        theirs = WriterConfig.from_json(progress["config"])
        if theirs != self.config:
            differ = [
                f"{k}: {v} (now {getattr(self.config, k)})"
                for k, v in asdict(theirs).items()
                if getattr(self.config, k) != v
            ]
            raise DatasetError(
                f"{self.progress_path}: an unfinished collection with other settings is here "
                f"({'; '.join(differ)}); rerun with those settings to resume, or pass --overwrite"
            )

    def _drop_uncommitted(self) -> None:
        """Remove staged files of an episode whose commit did not complete."""
        if not self.staging.is_dir():
            return
        committed = {f"episode-{r.episode_index:06d}" for r in self.episodes}
        for path in self.staging.iterdir():
            if path.name.split(".")[0] not in committed:
                path.unlink()
        for record in self.episodes:
            self._load_staged(record.episode_index)  # fails loudly if a committed file is gone

    def _segment(self, index: int, view: str) -> Path:
        return self.staging / f"episode-{index:06d}.{view}.mp4"

    def _load_staged(self, index: int) -> dict[str, np.ndarray]:
        path = self.staging / f"episode-{index:06d}.npz"
        try:
            with np.load(path) as staged:
                arrays = {name: staged[name] for name in staged.files}
        except (OSError, ValueError) as error:
            raise DatasetError(
                f"{path}: staged episode {index} is missing or corrupt ({error}); "
                "pass --overwrite to start again"
            ) from error
        for view in self.config.views:
            if not self._segment(index, view).is_file():
                raise DatasetError(f"{self._segment(index, view)}: staged video is missing")
        return arrays

    def _check_episode(self, episode: Episode) -> None:
        episode.validate()
        if len(episode) == 0:
            raise InvalidValueError(f"episode of task {episode.task!r} has no frames")
        missing = [v for v in self.config.views if v not in episode.images]
        if missing:
            raise InvalidValueError(
                f"episode of task {episode.task!r} lacks views {missing}; "
                f"this dataset records {list(self.config.views)}"
            )
        for view in self.config.views:
            shape = episode.images[view].shape[1:3]
            if tuple(shape) != self.config.image_size:
                raise InvalidValueError(
                    f"episode images[{view!r}] are {shape[0]}×{shape[1]}, "
                    f"this dataset records {self.config.image_size[0]}×{self.config.image_size[1]}"
                )
        missing = [s for s in self.config.label_sources if s not in episode.camera_labels]
        if missing:
            raise InvalidValueError(
                f"episode of task {episode.task!r} lacks camera-label sources {missing}"
            )

    def _data_columns(
        self, staged: list[dict[str, np.ndarray]], tasks: list[str], privileged: bool
    ) -> dict[str, np.ndarray]:
        lengths = [r.length for r in self.episodes]
        task_of = {task: i for i, task in enumerate(tasks)}
        frame_index = np.concatenate([np.arange(n) for n in lengths]).astype(np.int64)
        columns = {
            OBS_STATE: np.concatenate([s["state"] for s in staged]),
            ACTION: np.concatenate([s["action"] for s in staged]),
            PHASE: np.concatenate([s["phase"] for s in staged]).astype(np.int64),
        }
        if privileged:
            columns[OBS_PRIVILEGED] = np.concatenate([s[STAGED_PRIVILEGED] for s in staged])
        for source in self.config.label_sources:
            columns[camera_label_key(source)] = np.concatenate(
                [s[f"labels.{source}"] for s in staged]
            )
        columns |= {
            TIMESTAMP: (frame_index / self.config.fps).astype(np.float32),
            FRAME_INDEX: frame_index,
            EPISODE_INDEX: np.repeat(np.arange(len(lengths)), lengths).astype(np.int64),
            INDEX: np.arange(sum(lengths), dtype=np.int64),
            TASK_INDEX: np.repeat([task_of[r.prompt] for r in self.episodes], lengths).astype(
                np.int64
            ),
        }
        return columns

    def _episode_stats(
        self, columns: dict[str, np.ndarray], staged: list[dict[str, np.ndarray]]
    ) -> list[dict[str, stats.Stats]]:
        bounds = np.cumsum([0] + [r.length for r in self.episodes])
        result = []
        for i, record in enumerate(self.episodes):
            rows = slice(bounds[i], bounds[i + 1])
            episode_stats = {
                key: stats.numeric_stats(values[rows]) for key, values in columns.items()
            }
            episode_stats |= stats.from_json(record.image_stats)
            result.append(episode_stats)
        return result


def parquet_size(table: pa.Table) -> int:
    """Bytes of `table` written as a parquet file (in memory)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return int(sink.getvalue().size)


def file_members(placed: list[tuple[int, int]]) -> dict[tuple[int, int], list[int]]:
    """(chunk, file) → the indices of the episodes placed in it, files in order."""
    members: dict[tuple[int, int], list[int]] = {}
    for i, chunk_file in enumerate(placed):
        members.setdefault(chunk_file, []).append(i)
    return members
