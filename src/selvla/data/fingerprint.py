"""A dataset's content fingerprint: whether two folders hold the same recorded demonstrations.

A collection is deterministic (same code, same seeds, same renderer: byte-identical files), so a
study whose work folder is lost can collect its data again and check, through the fingerprint,
that later presets train on the demonstrations the earlier ones did. Label sources added after
the collection (`add_label_source`: VLM or noisy labels) are left out: they are what a study
derives from the demonstrations, not the demonstrations.
"""

import hashlib
import os
from pathlib import Path

import numpy as np

from selvla.core.constants import CAMERA_LABEL_PREFIX
from selvla.data import layout
from selvla.data.reader import DatasetReader, column_to_numpy


def fingerprint(path: str | os.PathLike[str]) -> str:
    """sha256 (first 16 hex digits) of what the collection recorded: every data column (its
    name, dtype, shape and values; label sources only those the collection wrote) and every
    video file's bytes, in a fixed order. A dataset written by other tools (no collection
    record) is fingerprinted without any label source."""
    reader = DatasetReader(path, cache_dir=None)
    collected = (reader.collection or {}).get("config", {}).get("label_sources", [])
    recorded = {CAMERA_LABEL_PREFIX + source for source in collected}
    digest = hashlib.sha256()
    for name in sorted(reader.data.column_names):
        if name.startswith(CAMERA_LABEL_PREFIX) and name not in recorded:
            continue
        values = np.ascontiguousarray(column_to_numpy(reader.data.column(name)))
        digest.update(f"{name}:{values.dtype.str}:{values.shape}".encode())
        digest.update(values.tobytes())
    for video in sorted(Path(reader.root).glob(layout.VIDEO_PATH.split("/")[0] + "/**/*.mp4")):
        digest.update(str(video.relative_to(reader.root)).encode())
        digest.update(video.read_bytes())
    return digest.hexdigest()[:16]
