"""Videos of episodes: the views side by side with the phase written on each frame.

Owns frame composition (PIL text) and H.264 encoding (PyAV, libx264). Knows nothing of how the
episode was produced.
"""

from collections.abc import Sequence
from pathlib import Path

import av
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from selvla.core.atomic import atomic_path
from selvla.core.constants import FPS, PHASES, ROUTED_VIEWS
from selvla.core.episode import Episode
from selvla.core.errors import InvalidValueError

CAPTION_HEIGHT = 28


def compose_frame(views: dict[str, np.ndarray], caption: str, scale: int = 1) -> np.ndarray:
    """One video frame: the views side by side, each labelled, under a caption bar.

    Args:
        views: view name → uint8[H, W, 3] (all the same size).
        caption: text of the top bar (e.g. the phase).
        scale: integer upscaling of the views (nearest neighbour, so pixels stay honest).
    Returns:
        uint8[CAPTION_HEIGHT + H·scale, V·W·scale, 3].
    """
    tiles = [np.kron(image, np.ones((scale, scale, 1), dtype=np.uint8)) for image in views.values()]
    strip = np.concatenate(tiles, axis=1)
    canvas = Image.new("RGB", (strip.shape[1], strip.shape[0] + CAPTION_HEIGHT), (20, 20, 24))
    canvas.paste(Image.fromarray(strip), (0, CAPTION_HEIGHT))
    draw = ImageDraw.Draw(canvas)
    font = ImageFont.load_default()
    draw.text((6, 7), caption, fill=(240, 240, 240), font=font)
    width = tiles[0].shape[1]
    for i, name in enumerate(views):
        draw.text((i * width + 4, CAPTION_HEIGHT + 3), name, fill=(255, 255, 0), font=font)
    return np.asarray(canvas)


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: int = FPS) -> Path:
    """Encode uint8[H, W, 3] frames to an H.264 MP4 at `path`, atomically."""
    if not frames:
        raise InvalidValueError("write_video: no frames to write")
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise InvalidValueError(f"video path must end in .mp4, got {path}")
    height, width = frames[0].shape[:2]
    # yuv420p needs even dimensions.
    height, width = height - height % 2, width - width % 2
    with atomic_path(path) as tmp, av.open(str(tmp), mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height = width, height
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": "20", "preset": "veryfast"}
        for image in frames:
            frame = av.VideoFrame.from_ndarray(
                np.ascontiguousarray(image[:height, :width]), format="rgb24"
            )
            container.mux(stream.encode(frame))
        container.mux(stream.encode(None))
    return path


def episode_frames(episode: Episode, scale: int = 2) -> list[np.ndarray]:
    """Composed frames of an episode, the phase and the oracle's informative views on each."""
    labels = episode.camera_labels.get("oracle")
    frames = []
    for t in range(len(episode)):
        caption = (
            f"{episode.task}  seed {episode.seed}  t={t:3d}  phase: {PHASES[episode.phase[t]]}"
        )
        if labels is not None:
            active = [view for view, on in zip(ROUTED_VIEWS, labels[t], strict=True) if on > 0.5]
            caption += f"  informative: {', '.join(active) or '-'}"
        views = {view: frames_[t] for view, frames_ in episode.images.items()}
        frames.append(compose_frame(views, caption, scale=scale))
    return frames
