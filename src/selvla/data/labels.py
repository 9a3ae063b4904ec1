"""Adding a camera-label source (`annotation.cameras.<source>`) to a finished dataset.

Rewrites only the parquet tables and the JSON metadata; videos (and so the decoded frame caches,
keyed by video size and mtime) stay as they are. Every data and episodes file is first written
beside its original, and only when all are written are they renamed over the originals; info.json
comes last. An interrupted call leaves the dataset as it was, or (killed among the renames) with
the new column in some files, which a rerun replaces. Knows nothing of how the labels were made
(oracle, VLM, noise).
"""

import os
import re
from contextlib import ExitStack

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from selvla.core import atomic
from selvla.core.constants import EPISODE_INDEX, INDEX, ROUTED_VIEWS, camera_label_key
from selvla.core.errors import DatasetError, InvalidValueError
from selvla.data import layout, stats, tables
from selvla.data.reader import DatasetReader

SOURCE_PATTERN = re.compile(r"^[a-z0-9_]+$")


def add_label_source(
    path: str | os.PathLike[str],
    source: str,
    labels: dict[int, np.ndarray],
    overwrite: bool = False,
) -> None:
    """Store `labels` as feature `annotation.cameras.<source>` of the dataset at `path`.

    Args:
        source: lower-case name, e.g. "vlm" or "noisy_0.2".
        labels: episode_index → float32[T, len(ROUTED_VIEWS)] in [0, 1], for every episode.
        overwrite: replace an existing source of that name.
    """
    if not SOURCE_PATTERN.match(source.replace(".", "_")):
        raise InvalidValueError(
            f"label source {source!r}: use lower-case letters, digits, '_' or '.'"
        )
    reader = DatasetReader(path, cache_dir=None)
    root = reader.root
    key = camera_label_key(source)
    if source in reader.label_sources and not overwrite:
        raise DatasetError(
            f"{root / layout.INFO_PATH}: label source {source!r} exists; pass overwrite=True "
            "to replace it"
        )
    column = _label_column(reader, source, labels)
    feature = layout.label_feature()

    features = {k: v for k, v in reader.features.items() if v["dtype"] != "video"}
    features[key] = feature
    episode_stats = {
        e.index: stats.numeric_stats(column[e.dataset_from_index : e.dataset_to_index])
        for e in reader.episodes
    }
    # Leaving the stack renames every written file over its original; an error removes them all.
    with ExitStack() as written:
        for chunk, file in sorted({e.data_file for e in reader.episodes}):
            data_path = layout.data_path(root, chunk, file)
            table = pq.read_table(data_path)
            rows = table.column(INDEX).to_numpy()
            table = _set_column(table, key, tables.column(column[rows], feature))
            table = tables.with_hf_metadata(table, {k: features[k] for k in table.column_names})
            pq.write_table(table, written.enter_context(atomic.atomic_path(data_path)))
        for episodes_path in sorted((root / layout.EPISODES_DIR).glob("chunk-*/file-*.parquet")):
            table = pq.read_table(episodes_path)
            indices = table.column(EPISODE_INDEX).to_pylist()
            for stat in layout.STAT_NAMES:
                values = [episode_stats[i][stat].tolist() for i in indices]
                table = _set_column(table, f"stats/{key}/{stat}", pa.array(values))
            pq.write_table(table, written.enter_context(atomic.atomic_path(episodes_path)))

    stats_json = stats.to_json(reader.stats)
    stats_json[key] = stats.to_json({key: stats.numeric_stats(column)})[key]
    atomic.write_json(root / layout.STATS_PATH, stats_json)
    info = dict(reader.info)
    info["features"] = {**reader.features, key: feature}
    atomic.write_json(root / layout.INFO_PATH, info)


def _label_column(reader: DatasetReader, source: str, labels: dict[int, np.ndarray]) -> np.ndarray:
    """All labels as float32[N, K-1] in dataset row order, after checking every episode."""
    expected = set(range(len(reader.episodes)))
    missing, extra = sorted(expected - set(labels)), sorted(set(labels) - expected)
    if missing or extra:
        raise InvalidValueError(
            f"labels for source {source!r} must cover episodes 0..{len(expected) - 1} exactly; "
            f"missing {missing[:10]}, unknown {extra[:10]}"
        )
    column = np.empty((reader.num_frames, len(ROUTED_VIEWS)), dtype=np.float32)
    for episode in reader.episodes:
        values = np.asarray(labels[episode.index])
        if values.shape != (episode.length, len(ROUTED_VIEWS)):
            raise InvalidValueError(
                f"labels[{episode.index}] for source {source!r}: expected shape "
                f"[{episode.length}, {len(ROUTED_VIEWS)}], got {list(values.shape)}"
            )
        if not np.all(np.isfinite(values)) or values.min() < 0 or values.max() > 1:
            raise InvalidValueError(
                f"labels[{episode.index}] for source {source!r}: values must lie in [0, 1]"
            )
        column[episode.dataset_from_index : episode.dataset_to_index] = values
    return column


def _set_column(table: pa.Table, name: str, values: pa.Array) -> pa.Table:
    if name in table.column_names:
        return table.set_column(table.column_names.index(name), name, values)
    return table.append_column(name, values)
