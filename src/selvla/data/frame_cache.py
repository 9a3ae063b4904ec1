"""Decoded video frames cached as memory-mapped .npy files, so a video is decoded once.

A cache file is keyed by the video's path, size and modification time: rewriting the video makes
the old cache unreachable (and it is removed). Knows nothing of datasets beyond a video path.
"""

import os
from pathlib import Path

import numpy as np

from selvla.core.atomic import atomic_path
from selvla.data import video


def cache_stem(video_path: Path, root: Path) -> str:
    return str(video_path.relative_to(root)).replace(os.sep, "__")


def cache_file(video_path: Path, cache_dir: Path, root: Path) -> Path:
    """The cache path of `video_path` (relative to the dataset `root`) for its current version."""
    stat = video_path.stat()
    return cache_dir / f"{cache_stem(video_path, root)}.{stat.st_size}.{stat.st_mtime_ns}.npy"


def load_frames(video_path: Path, fps: int, root: Path, cache_dir: Path | None) -> np.ndarray:
    """All frames of a video, uint8[N, H, W, 3]: memory-mapped from the cache when possible.

    cache_dir None decodes into memory. A cache folder that cannot be written (a read-only
    dataset) also falls back to memory.
    """
    if cache_dir is None:
        return video.decode(video_path, fps)
    if not video_path.is_file():
        return video.decode(video_path, fps)  # raises the missing-file error
    path = cache_file(video_path, cache_dir, root)
    if path.is_file():
        try:
            return np.load(path, mmap_mode="r")
        except (OSError, ValueError):
            path.unlink(missing_ok=True)  # a damaged cache is rebuilt, never trusted
    frames = video.decode(video_path, fps)
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        for stale in cache_dir.glob(cache_stem(video_path, root) + ".*.npy"):
            if stale != path:  # another process may be writing (or reading) the current one
                stale.unlink(missing_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.save(f, frames)
    except OSError:
        return frames
    return np.load(path, mmap_mode="r")
