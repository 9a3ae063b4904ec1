import io

import numpy as np
import pytest
from PIL import Image

from selvla.core.errors import InvalidValueError, UnknownNameError
from selvla.labeling.chunking import (
    ChunkConfig,
    build_chunk_inputs,
    chunk_bounds,
    encode_jpeg,
    frame_to_chunk,
    sample_indices,
    tile_views,
)


def test_paper_defaults():
    config = ChunkConfig()
    assert (config.frames_per_chunk, config.samples_per_chunk) == (30, 10)
    assert config.views == ("wrist", "external")


@pytest.mark.parametrize("length", [1, 9, 10, 29, 30, 31, 39, 40, 95, 300])
def test_bounds_cover_every_frame_once_without_stride(length):
    config = ChunkConfig()
    bounds = chunk_bounds(length, config)
    covered = np.concatenate([np.arange(s, e) for s, e in bounds])
    assert np.array_equal(covered, np.arange(length))
    assert all(e - s >= min(length, config.samples_per_chunk) for s, e in bounds)


def test_short_tail_merges_into_previous_chunk():
    assert chunk_bounds(95, ChunkConfig()) == [(0, 30), (30, 60), (60, 95)]
    assert chunk_bounds(100, ChunkConfig()) == [(0, 30), (30, 60), (60, 90), (90, 100)]
    assert chunk_bounds(0, ChunkConfig()) == []


def test_stride_gives_overlapping_chunks_ending_at_the_last_frame():
    bounds = chunk_bounds(100, ChunkConfig(stride=10))
    assert bounds[0] == (0, 30) and bounds[1] == (10, 40)
    assert bounds[-1][1] == 100
    assert [s for s, _ in bounds] == list(range(0, 71, 10))


def test_sample_indices_uniform_with_both_ends():
    picks = sample_indices(30, 60, 10)
    assert len(picks) == 10 and picks[0] == 30 and picks[-1] == 59
    assert np.all(np.diff(picks) >= 3) and len(set(picks)) == 10
    assert list(sample_indices(0, 4, 10)) == [0, 1, 2, 3]


def test_frame_to_chunk_nearest_centre():
    config = ChunkConfig(stride=10)
    bounds = chunk_bounds(60, config)  # (0,30) (10,40) (20,50) (30,60)
    owner = frame_to_chunk(60, bounds)
    assert owner[0] == 0 and owner[59] == len(bounds) - 1
    assert np.all(np.diff(owner) >= 0)
    for t, c in enumerate(owner):
        start, end = bounds[c]
        assert start <= t < end
    assert np.array_equal(
        frame_to_chunk(60, chunk_bounds(60, ChunkConfig())), np.repeat([0, 1], 30)
    )


def test_tiled_jpeg_has_views_side_by_side():
    a = np.zeros((16, 16, 3), np.uint8)
    b = np.full((16, 16, 3), 255, np.uint8)
    image = np.asarray(Image.open(io.BytesIO(encode_jpeg(tile_views([a, b]), 95))))
    assert image.shape == (16, 32, 3)
    assert image[:, :12].mean() < 20 and image[:, 20:].mean() > 235
    resized = Image.open(io.BytesIO(encode_jpeg(tile_views([a, b]), height=64)))
    assert resized.size == (128, 64)


def test_build_chunk_inputs_samples_images_and_gripper():
    rng = np.random.default_rng(0)
    frames = {v: rng.integers(0, 255, (65, 8, 8, 3), dtype=np.uint8) for v in ("wrist", "external")}
    gripper = np.linspace(0, 1, 65)
    chunks = build_chunk_inputs(3, 65, gripper, ChunkConfig(), frames)
    assert [(c.start, c.end) for c in chunks] == [(0, 30), (30, 65)]
    assert all(len(c.images) == len(c.frames) == len(c.gripper) == 10 for c in chunks)
    assert chunks[1].gripper[-1] == 1.0 and chunks[0].episode_index == 3
    no_images = build_chunk_inputs(3, 65, gripper, ChunkConfig(), None)
    assert no_images[0].images == () and no_images[0].frames == chunks[0].frames


def test_bad_configs_and_inputs_are_named():
    with pytest.raises(InvalidValueError, match="samples_per_chunk"):
        ChunkConfig(samples_per_chunk=40)
    with pytest.raises(InvalidValueError, match="stride"):
        ChunkConfig(stride=0)
    with pytest.raises(UnknownNameError, match="did you mean 'wrist'"):
        ChunkConfig(views=("wirst",))
    with pytest.raises(InvalidValueError, match="gripper must be float"):
        build_chunk_inputs(0, 10, np.zeros(9), ChunkConfig(), None)
    with pytest.raises(InvalidValueError, match="no frames for view 'external'"):
        build_chunk_inputs(
            0, 10, np.zeros(10), ChunkConfig(), {"wrist": np.zeros((10, 4, 4, 3), np.uint8)}
        )
    with pytest.raises(InvalidValueError, match="share their height"):
        tile_views([np.zeros((4, 4, 3), np.uint8), np.zeros((5, 4, 3), np.uint8)])
