"""A writer killed with SIGKILL mid-collection: the folder refuses to load, a rerun resumes it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from selvla.core.constants import ACTION, image_key
from selvla.core.errors import DatasetError
from selvla.data import DatasetReader, DatasetWriter, WriterConfig, layout
from synthetic import SIZE, make_episode

WRITER = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parents[1])!r})  # tests/, where synthetic is
from synthetic import SIZE, make_episode
from selvla.data import DatasetWriter, WriterConfig
writer = DatasetWriter(sys.argv[1], WriterConfig(image_size=(SIZE, SIZE)))
for seed in range(10_000):  # far more than the test lets it write
    writer.add_episode(make_episode(12, seed))
"""


def committed(root: Path) -> int:
    try:
        return len(json.loads((root / layout.PROGRESS_FILE).read_text())["episodes"])
    except (OSError, ValueError, KeyError):
        return 0


def test_sigkill_mid_write_then_resume(tmp_path):
    root = tmp_path / "ds"
    process = subprocess.Popen([sys.executable, "-c", WRITER, str(root)])
    try:
        deadline = time.monotonic() + 60
        while committed(root) < 3:
            assert process.poll() is None, "writer died on its own"
            assert time.monotonic() < deadline, "writer too slow"
            time.sleep(0.01)
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait()

    with pytest.raises(DatasetError, match="unfinished"):
        DatasetReader(root)
    with DatasetWriter(root, WriterConfig(image_size=(SIZE, SIZE))) as writer:
        n = len(writer.episodes)
        assert n >= 3
        writer.add_episode(make_episode(12, n))
        writer.finalize()
    reader = DatasetReader(root, cache_dir=None)
    assert len(reader.episodes) == n + 1 and reader.num_frames == 12 * (n + 1)
    for i in range(n + 1):
        expected = make_episode(12, i)
        np.testing.assert_array_equal(reader.column(ACTION, i), expected.action)
        assert reader.frames(i, "tactile").shape == expected.images["tactile"].shape
    assert reader.stats[image_key("wrist")]["count"][0] == 12 * (n + 1)
