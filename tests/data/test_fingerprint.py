"""The dataset fingerprint: the same for the same recorded demonstrations, whatever label sources
were added afterwards; different when a recorded value or a video differs."""

import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from selvla.core import atomic
from selvla.core.constants import ACTION
from selvla.data import DatasetReader, add_label_source, layout
from selvla.data.fingerprint import fingerprint


def _collected(tmp_path, dataset_root, name):
    """A copy of the fixture dataset whose collection recorded the oracle labels."""
    root = shutil.copytree(dataset_root, tmp_path / name)
    atomic.write_json(root / layout.COLLECTION_PATH, {"config": {"label_sources": ["oracle"]}})
    return root


def _labels(reader, value):
    return {e.index: np.full((e.length, 3), value, np.float32) for e in reader.episodes}


def test_labels_added_after_the_collection_leave_the_fingerprint_as_it_was(tmp_path, dataset_root):
    root = _collected(tmp_path, dataset_root, "a")
    before = fingerprint(root)
    assert fingerprint(_collected(tmp_path, dataset_root, "b")) == before
    add_label_source(root, "vlm", _labels(DatasetReader(root), 1.0))
    assert fingerprint(root) == before
    add_label_source(root, "oracle", _labels(DatasetReader(root), 0.0), overwrite=True)
    assert fingerprint(root) != before  # the collection's own labels are part of it


def test_a_changed_action_video_or_prompt_changes_the_fingerprint(tmp_path, dataset_root):
    before = fingerprint(_collected(tmp_path, dataset_root, "a"))
    acted = _collected(tmp_path, dataset_root, "b")
    data = next(acted.glob("data/*/*.parquet"))
    table = pq.read_table(data)
    column = table.column(ACTION).combine_chunks()
    values = column.flatten().to_numpy().copy()
    values[0] += 1e-3
    changed = pa.FixedSizeListArray.from_arrays(pa.array(values), column.type.list_size)
    pq.write_table(table.set_column(table.schema.get_field_index(ACTION), ACTION, changed), data)
    assert fingerprint(acted) != before
    filmed = _collected(tmp_path, dataset_root, "c")
    video = next(filmed.glob("videos/*/*/*.mp4"))
    video.write_bytes(video.read_bytes() + b"\0")
    assert fingerprint(filmed) != before
    told = _collected(tmp_path, dataset_root, "d")
    tasks = pq.read_table(told / layout.TASKS_PATH)
    prompts = pa.array([f"{p}, gently" for p in tasks.column("task").to_pylist()])
    pq.write_table(tasks.set_column(tasks.schema.get_field_index("task"), "task", prompts),
                   told / layout.TASKS_PATH)  # fmt: skip
    assert fingerprint(told) != before
