"""`selvla data view`: an episode as a video, its cameras side by side over timeline strips.

Under the camera tiles: a phase strip (one colour per phase, the current phase named) and, per
label source, one on/off strip per routed view; a cursor marks the current frame. Knows only the
reader's per-episode access; rendering is numpy + Pillow, encoding goes through `video`.
"""

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from selvla.core.constants import CAMERA_LABEL_PREFIX, PHASE, PHASES, ROUTED_VIEWS
from selvla.data import layout, video
from selvla.data.reader import DatasetReader

CAPTION = 12
ROW = 12
LEGEND = 84
PALETTE = np.array(
    [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
        [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    ],
    dtype=np.uint8,
)  # fmt: skip
ON, OFF = np.array([40, 200, 80], np.uint8), np.array([45, 45, 45], np.uint8)


def render_episode(
    reader: DatasetReader, episode_index: int, out: str | Path, tile: int = 128
) -> Path:
    """Write episode `episode_index` of `reader` to the MP4 `out`; returns its path."""
    episode = reader.episode(episode_index)
    frames = {view: reader.frames(episode_index, view) for view in reader.views}
    phase = reader.column(PHASE, episode_index).reshape(-1)
    labels = {
        source: reader.column(CAMERA_LABEL_PREFIX + source, episode_index)
        for source in reader.label_sources
    }
    rows = [("phase", _phase_row(phase))]
    for source, values in labels.items():
        for k, view in enumerate(ROUTED_VIEWS):
            rows.append((f"{source}:{view}", _binary_row(values[:, k])))
    width = _even(max(tile * len(frames), LEGEND + 64))
    timeline = _timeline(rows, width, episode.length)
    scale = max(1, tile // max(f.shape[1] for f in frames.values()))
    header = _header(list(frames), tile, width)

    rendered = []
    for t in range(episode.length):
        tiles = [
            _fit(np.kron(frames[v][t], np.ones((scale, scale, 1), np.uint8)), tile) for v in frames
        ]
        strip = np.concatenate(tiles, axis=1)
        body = np.zeros((tile, width, 3), np.uint8)
        body[:, : strip.shape[1]] = strip
        lines = timeline.copy()
        x = LEGEND + int((width - LEGEND) * (t + 0.5) / episode.length)
        lines[:, x] = 255
        image = Image.fromarray(np.concatenate([header, body, lines]))
        name = PHASES[phase[t]] if 0 <= phase[t] < len(PHASES) else str(phase[t])
        ImageDraw.Draw(image).text((2, tile + CAPTION + 1), name[:12], fill=(255, 255, 255))
        rendered.append(np.asarray(image))
    stack = np.stack(rendered)
    if stack.shape[1] % 2:
        stack = np.concatenate([stack, np.zeros_like(stack[:, :1])], axis=1)
    out = Path(out)
    video.encode_frames(out, stack, reader.fps, layout.CODECS["h264"])
    return out


def _phase_row(phase: np.ndarray) -> np.ndarray:
    return PALETTE[np.asarray(phase) % len(PALETTE)]


def _binary_row(values: np.ndarray) -> np.ndarray:
    return np.where(np.asarray(values)[:, None] > 0.5, ON, OFF)


def _timeline(rows: list[tuple[str, np.ndarray]], width: int, length: int) -> np.ndarray:
    """Static strips: a legend column, then one coloured row per strip over time."""
    image = np.zeros((ROW * len(rows), width, 3), np.uint8)
    columns = ((np.arange(width - LEGEND) + 0.5) * length / (width - LEGEND)).astype(int)
    for i, (_, colours) in enumerate(rows):
        image[i * ROW + 1 : (i + 1) * ROW, LEGEND:] = colours[columns][None]
    canvas = Image.fromarray(image)
    draw = ImageDraw.Draw(canvas)
    for i, (name, _) in enumerate(rows[1:], start=1):
        draw.text((2, i * ROW - 2), name[:14], fill=(220, 220, 220))
    return np.asarray(canvas).copy()


def _header(views: list[str], tile: int, width: int) -> np.ndarray:
    canvas = Image.new("RGB", (width, CAPTION))
    draw = ImageDraw.Draw(canvas)
    for i, view in enumerate(views):
        draw.text((i * tile + 2, 0), view, fill=(255, 255, 255))
    return np.asarray(canvas)


def _fit(image: np.ndarray, tile: int) -> np.ndarray:
    """Crop or pad an upscaled frame to tile×tile."""
    out = np.zeros((tile, tile, 3), np.uint8)
    h, w = min(tile, image.shape[0]), min(tile, image.shape[1])
    out[:h, :w] = image[:h, :w]
    return out


def _even(n: int) -> int:
    return n + n % 2
