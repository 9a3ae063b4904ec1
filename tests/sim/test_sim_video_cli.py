"""Video writing and `selvla sim render|tasks`."""

import json

import av
import numpy as np
import pytest

from selvla.cli import main as selvla
from selvla.core.errors import InvalidValueError
from selvla.sim.video import compose_frame, write_video


def test_write_video_round_trips_through_pyav(tmp_path):
    frames = [np.full((20, 30, 3), 10 * i, dtype=np.uint8) for i in range(5)]
    path = write_video(tmp_path / "clip.mp4", frames)
    with av.open(str(path)) as container:
        decoded = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(decoded) == 5 and decoded[0].shape == (20, 30, 3)
    with pytest.raises(InvalidValueError, match=r"\.mp4"):
        write_video(tmp_path / "clip.avi", frames)


def test_compose_frame_puts_views_side_by_side():
    views = {"wrist": np.zeros((8, 8, 3), np.uint8), "thermal": np.ones((8, 8, 3), np.uint8)}
    frame = compose_frame(views, "phase: grasping", scale=2)
    assert frame.shape[1] == 32 and frame.shape[0] > 16


def test_sim_render_writes_a_video(tmp_path, capsys):
    out = tmp_path / "episode.mp4"
    rc = selvla(
        [
            "sim",
            "render",
            "--task",
            "valve_operation",
            "--seed",
            "0",
            "--out",
            str(out),
            "--size",
            "16",
            "--scale",
            "1",
        ]
    )
    assert rc == 0 and out.stat().st_size > 0
    assert "button_held=ok" in capsys.readouterr().out


def test_sim_cli_reports_bad_names(capsys):
    assert selvla(["sim", "render", "--task", "valve", "--out", "x.mp4"]) == 2
    assert "valid: battery_sorting" in capsys.readouterr().err
    assert selvla(["sim", "tasks", "--task", "wire_selection"]) == 0
    spec = json.loads(capsys.readouterr().out)["wire_selection"]
    assert spec["oracle"]["lifting"] == ["tactile"]
