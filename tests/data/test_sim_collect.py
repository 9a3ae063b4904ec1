"""Round trip with the real simulator: collect 2 expert episodes, load them, same values."""

import numpy as np
import pytest

sim = pytest.importorskip("selvla.sim")  # MuJoCo renders headless: see tests/conftest.py

from selvla.core.constants import (  # noqa: E402
    ACTION,
    ACTION_IS_PAD,
    OBS_STATE,
    PHASE,
    VIEWS,
    camera_label_key,
    image_key,
)
from selvla.data import Dataset, DatasetReader  # noqa: E402
from selvla.data.collect import CollectPlan, collect  # noqa: E402
from selvla.data.sim_expert import SimExpert  # noqa: E402
from selvla.data.writer import WriterConfig  # noqa: E402


def test_collect_two_expert_episodes_and_load_them(tmp_path):
    task = sim.TASK_NAMES[0]
    recorded = []
    expert = SimExpert()

    def recording(*args, **kwargs):
        episode = expert(*args, **kwargs)
        recorded.append(episode)
        return episode

    config = WriterConfig(image_size=(32, 32))
    report = collect(tmp_path / "ds", CollectPlan((task,), 2), recording, config, progress=False)
    expert.close()
    kept = [e for e in recorded if all(e.success.values())]
    assert report.episodes == 2 and len(kept) == 2

    reader = DatasetReader(tmp_path / "ds")
    assert reader.fps == 15 and reader.views == VIEWS
    assert reader.tasks == [sim.get_task_spec(task).prompt]
    for i, episode in enumerate(kept):
        assert reader.episode(i).seed == episode.seed
        np.testing.assert_array_equal(reader.column(OBS_STATE, i), episode.state)
        np.testing.assert_array_equal(reader.column(ACTION, i), episode.action)
        np.testing.assert_array_equal(reader.column(PHASE, i), episode.phase)
        np.testing.assert_array_equal(
            reader.column(camera_label_key("oracle"), i), episode.camera_labels["oracle"]
        )
        for view in VIEWS:
            error = np.abs(reader.frames(i, view).astype(int) - episode.images[view])
            assert error.mean() < 6.0, (view, error.mean())  # lossy yuv420p on rendered scenes

    dataset = Dataset(tmp_path / "ds", horizon=16)
    last = dataset[len(kept[0]) - 1]
    assert last[ACTION_IS_PAD].sum() == 15
    np.testing.assert_array_equal(last[ACTION][0], kept[0].action[-1])
    assert last[image_key("wrist")].shape == (32, 32, 3)
