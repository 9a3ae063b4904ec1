"""A dataset's content fingerprint: whether two folders hold the same recorded demonstrations.

A collection is deterministic (same code, seeds, renderer and encoder build: byte-identical
files, checked on one machine), so a study whose work folder is lost can collect its data again
and check, through the fingerprint, that later presets train on the demonstrations the earlier
ones did. Label sources added after the collection (`add_label_source`: VLM or noisy labels)
are left out: they are what a study derives from the demonstrations, not the demonstrations.
"""

import hashlib
import json
import os

import numpy as np

from selvla.core.constants import CAMERA_LABEL_PREFIX
from selvla.data.reader import DatasetReader, column_to_numpy

BLOCK = 1 << 20
"""Bytes of a video file read at a time."""


def fingerprint(path: str | os.PathLike[str]) -> str:
    """sha256 (first 16 hex digits) of what the collection recorded: the prompts, the episodes
    (seeds, lengths, file spans; not their statistics), every data column (its name, dtype,
    shape and values; label sources only those the collection wrote) and the bytes of every
    video file the episodes reference, in a fixed order. A dataset written by other tools (no
    collection record) is fingerprinted without any label source."""
    reader = DatasetReader(path, cache_dir=None)
    digest = hashlib.sha256()
    episodes = reader.episodes_table(with_stats=False).to_pylist()
    digest.update(json.dumps([reader.tasks, episodes], sort_keys=True, default=str).encode())
    collected = (reader.collection or {}).get("config", {}).get("label_sources", [])
    recorded = {CAMERA_LABEL_PREFIX + source for source in collected}
    for name in sorted(reader.data.column_names):
        if name.startswith(CAMERA_LABEL_PREFIX) and name not in recorded:
            continue
        values = np.ascontiguousarray(column_to_numpy(reader.data.column(name)))
        digest.update(f"{name}:{values.dtype.str}:{values.shape}".encode())
        digest.update(values.tobytes())
    for video in reader.video_files():
        digest.update(str(video.relative_to(reader.root)).encode())
        with open(video, "rb") as stream:
            while block := stream.read(BLOCK):
                digest.update(block)
    return digest.hexdigest()[:16]
