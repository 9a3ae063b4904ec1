"""Merging datasets: every episode of several datasets, in order, written into one new dataset.

What a DAgger round trains on: the demonstrations and the labelled policy rollouts together, as
one dataset, so that its statistics, normaliser and sampler cover both. Episodes are read back
(`read_episode`) and written again through `DatasetWriter`, so the merge resumes like a
collection (a rerun continues after the last committed episode) and is finalised atomically.
Frames come back exactly from a lossless codec; a lossy one encodes them a second time.

Knows nothing of the simulator or of torch.
"""

import os
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from selvla.core.constants import (
    ACTION,
    OBS_PRIVILEGED,
    OBS_STATE,
    PHASE,
    camera_label_key,
    image_key,
)
from selvla.core.episode import Episode
from selvla.core.errors import DatasetError
from selvla.data.reader import DatasetReader
from selvla.data.writer import DatasetWriter, WriterConfig


def read_episode(reader: DatasetReader, index: int) -> Episode:
    """Episode `index` of a dataset as an `Episode`: frames of every view, state, action,
    phase, every camera-label source and the privileged input when recorded. Sub-task success
    is not stored in a dataset, so it comes back empty."""
    info = reader.episode(index)
    return Episode(
        task=info.task_name,
        prompt=info.prompt,
        seed=info.seed,
        images={view: reader.frames(index, view) for view in reader.views},
        state=reader.column(OBS_STATE, index).astype("float32"),
        action=reader.column(ACTION, index).astype("float32"),
        phase=reader.column(PHASE, index).astype("int64"),
        camera_labels={
            source: reader.column(camera_label_key(source), index).astype("float32")
            for source in reader.label_sources
        },
        privileged=(
            reader.column(OBS_PRIVILEGED, index).astype("float32").reshape(-1, 1)
            if reader.has_privileged
            else None
        ),
    )


def matching_config(reader: DatasetReader, codec: str) -> WriterConfig:
    """A writer config that takes `reader`'s episodes: its views, frame size, label sources and
    rate, stored with `codec`."""
    height, width = reader.features[image_key(reader.views[0])]["shape"][:2]
    return WriterConfig(
        views=reader.views,
        image_size=(height, width),
        label_sources=reader.label_sources,
        fps=reader.fps,
        codec=codec,
    )


def merge(
    out: str | os.PathLike[str],
    sources: Sequence[str | os.PathLike[str]],
    config: WriterConfig,
    progress: bool = True,
) -> int:
    """Write every episode of `sources` (finished datasets, in order) into a new dataset at
    `out`; resume an unfinished merge of the same sources. Returns the episodes written.

    Raises DatasetError if `out` holds an unfinished merge of other sources, or a finished
    dataset (choose another folder)."""
    names = [str(Path(source)) for source in sources]
    if not names:
        raise DatasetError("merge: no source datasets given")
    readers = [DatasetReader(source, cache_dir=None) for source in names]
    with DatasetWriter(out, config) as writer:
        if writer.state and writer.state.get("merge") != names:
            raise DatasetError(
                f"{writer.progress_path}: an unfinished merge of {writer.state.get('merge')} is "
                f"here, not of {names}; rerun with those sources, or choose another folder"
            )
        writer.save_state({"merge": names})
        order = [(reader, i) for reader in readers for i in range(len(reader.episodes))]
        done = len(writer.episodes)
        for reader, index in tqdm(order[done:], desc="merge", unit="ep", disable=not progress):
            writer.add_episode(read_episode(reader, index))
        writer.finalize(collection={"merge": names, "config": config.to_json()})
        return len(order)
