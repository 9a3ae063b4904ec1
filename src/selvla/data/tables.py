"""The parquet tables of a LeRobotDataset v3.0: frames, episodes and tasks, as Arrow tables.

Owns column names, Arrow types and the schema metadata that LeRobot's readers (Hugging Face
`datasets`, pandas) expect, so that the files open there with the right types. Knows nothing of
how the values were produced.
"""

import json
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import pyarrow as pa

from selvla.core.constants import EPISODE_INDEX, TASK_INDEX
from selvla.data import layout
from selvla.data.stats import Stats

TASK_COLUMN = "task"
"""tasks.parquet stores the prompt as the pandas index; LeRobot reads `tasks.index`."""
PANDAS_INDEX_COLUMN = "__index_level_0__"

VideoSpan = tuple[int, int, float, float]
"""(chunk_index, file_index, from_timestamp, to_timestamp); seconds from the file's start."""


class EpisodeLike(Protocol):
    episode_index: int
    task_name: str
    prompt: str
    seed: int
    length: int


def column(values: np.ndarray, feature: dict[str, Any]) -> pa.Array:
    """A numpy column [N] or [N, D] as the Arrow type LeRobot writes for `feature`."""
    dtype = pa.from_numpy_dtype(np.dtype(feature["dtype"]))
    values = values.astype(feature["dtype"], copy=False)
    if list(feature["shape"]) == [1]:
        return pa.array(values.reshape(-1), type=dtype)
    width = int(np.prod(feature["shape"]))
    flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=dtype)
    return pa.FixedSizeListArray.from_arrays(flat, width)


def hf_feature(feature: dict[str, Any]) -> dict[str, Any]:
    """The Hugging Face `datasets` feature spec of a numeric feature (for schema metadata)."""
    value = {"dtype": feature["dtype"], "_type": "Value"}
    if list(feature["shape"]) == [1]:
        return value
    return {"feature": value, "length": int(feature["shape"][0]), "_type": "Sequence"}


def data_table(columns: dict[str, np.ndarray], features: dict[str, dict[str, Any]]) -> pa.Table:
    """The frames table: one column per non-video feature, in feature order."""
    names = [k for k, ft in features.items() if ft["dtype"] != "video"]
    arrays = [column(columns[k], features[k]) for k in names]
    table = pa.table(dict(zip(names, arrays, strict=True)))
    return with_hf_metadata(table, {k: features[k] for k in names})


def with_hf_metadata(table: pa.Table, features: dict[str, dict[str, Any]]) -> pa.Table:
    hf = {"info": {"features": {k: hf_feature(ft) for k, ft in features.items()}}}
    metadata = dict(table.schema.metadata or {})
    metadata[b"huggingface"] = json.dumps(hf).encode()
    return table.replace_schema_metadata(metadata)


def episodes_table(
    records: Sequence[EpisodeLike],
    data_files: Sequence[tuple[int, int]],
    videos: Mapping[str, Sequence[VideoSpan]],
    per_episode: list[dict[str, Stats]],
) -> pa.Table:
    """meta/episodes: one row per episode, with file pointers, video spans and flat stats.

    `data_files` holds each episode's data (chunk_index, file_index); `videos` each camera
    feature's spans, one per episode.
    """
    lengths = np.array([r.length for r in records], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    zeros = np.zeros(len(records), dtype=np.int64)
    table: dict[str, Any] = {
        EPISODE_INDEX: pa.array([r.episode_index for r in records], pa.int64()),
        "tasks": pa.array([[r.prompt] for r in records], pa.list_(pa.string())),
        "length": pa.array(lengths),
        "data/chunk_index": pa.array([chunk for chunk, _ in data_files], pa.int64()),
        "data/file_index": pa.array([file for _, file in data_files], pa.int64()),
        "dataset_from_index": pa.array(starts),
        "dataset_to_index": pa.array(starts + lengths),
    }
    for key, spans in videos.items():
        table[f"videos/{key}/chunk_index"] = pa.array([s[0] for s in spans], pa.int64())
        table[f"videos/{key}/file_index"] = pa.array([s[1] for s in spans], pa.int64())
        table[f"videos/{key}/from_timestamp"] = pa.array([s[2] for s in spans], pa.float64())
        table[f"videos/{key}/to_timestamp"] = pa.array([s[3] for s in spans], pa.float64())
    for key in per_episode[0] if per_episode else ():
        for stat in per_episode[0][key]:
            values = [np.asarray(s[key][stat]).tolist() for s in per_episode]
            table[f"stats/{key}/{stat}"] = pa.array(values)
    table["meta/episodes/chunk_index"] = pa.array(zeros)
    table["meta/episodes/file_index"] = pa.array(zeros)
    table[layout.TASK_NAME] = pa.array([r.task_name for r in records], pa.string())
    table[layout.SEED] = pa.array([r.seed for r in records], pa.int64())
    return pa.table(table)


def tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet: column task_index, the prompt as the (pandas) index named "task"."""
    table = pa.table(
        {
            TASK_INDEX: pa.array(np.arange(len(tasks)), pa.int64()),
            TASK_COLUMN: pa.array(tasks, pa.string()),
        }
    )
    pandas_meta = {
        "index_columns": [TASK_COLUMN],
        "column_indexes": [],
        "columns": [
            {
                "name": TASK_INDEX,
                "field_name": TASK_INDEX,
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": TASK_COLUMN,
                "field_name": TASK_COLUMN,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def read_tasks(table: pa.Table) -> list[str]:
    """Prompts by task_index from a tasks table written by SelVLA or by LeRobot (pandas)."""
    names = table.column_names
    task_column = next((c for c in (TASK_COLUMN, PANDAS_INDEX_COLUMN) if c in names), None)
    if task_column is None or TASK_INDEX not in names:
        raise KeyError(f"columns {names} lack {TASK_INDEX!r} and the task strings")
    indices = table.column(TASK_INDEX).to_numpy()
    prompts = table.column(task_column).to_pylist()
    ordered = [""] * len(prompts)
    for index, prompt in zip(indices, prompts, strict=True):
        ordered[int(index)] = prompt
    return ordered
