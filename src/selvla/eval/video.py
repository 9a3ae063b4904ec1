"""Rollout videos: the views side by side with the router weights and the oracle labels drawn
under them. Owns drawing (PIL) and encoding (PyAV, H.264); knows nothing of envs or policies."""

from pathlib import Path

import av
import numpy as np
from PIL import Image, ImageDraw

from selvla.core import atomic
from selvla.core.constants import FPS, ROUTED_VIEWS

PANEL = 44
"""Pixel height of the bar panel under the images."""

COLOURS = {"external": (60, 110, 230), "thermal": (230, 60, 50), "tactile": (40, 170, 70)}


def annotate(
    views: dict[str, np.ndarray],
    weights: np.ndarray | None,
    oracle: np.ndarray,
    text: str,
    scale: int = 2,
) -> np.ndarray:
    """One video frame: views [H, W, 3] side by side (upscaled), a bar per routed view (router
    weight, filled; oracle label, outlined) and a caption. Returns uint8 [H', W', 3]."""
    strip = np.concatenate(list(views.values()), axis=1)
    image = Image.fromarray(strip).resize((strip.shape[1] * scale, strip.shape[0] * scale))
    canvas = Image.new("RGB", (image.width, image.height + PANEL), (20, 20, 20))
    canvas.paste(image, (0, 0))
    draw = ImageDraw.Draw(canvas)
    for x, name in enumerate(views):
        draw.text((x * image.width // len(views) + 3, 2), name, fill=(255, 255, 0))
    bar_w = max(30, image.width // (2 * len(ROUTED_VIEWS)))
    for i, view in enumerate(ROUTED_VIEWS):
        x0, y0 = 6 + i * (bar_w + 60), image.height + 6
        draw.text((x0, y0), view[:4], fill=(220, 220, 220))
        bx = x0 + 28
        draw.rectangle((bx, y0 + 2, bx + bar_w, y0 + 12), outline=(90, 90, 90))
        if weights is not None and np.isfinite(weights[i]):
            fill = int(bar_w * float(np.clip(weights[i], 0, 1)))
            draw.rectangle((bx, y0 + 2, bx + fill, y0 + 12), fill=COLOURS[view])
        if oracle[i] > 0.5:
            draw.rectangle((bx - 1, y0 + 1, bx + bar_w + 1, y0 + 13), outline=(255, 255, 255))
    draw.text((6, image.height + 26), text, fill=(220, 220, 220))
    return np.asarray(canvas)


def write_video(path: Path, frames: list[np.ndarray], fps: int = FPS) -> Path:
    """Encode RGB frames (all the same size) as an H.264 MP4, atomically."""
    height, width = frames[0].shape[:2]
    height, width = height - height % 2, width - width % 2  # yuv420p needs even sides
    with atomic.atomic_path(path) as tmp, av.open(str(tmp), mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"crf": "23", "preset": "veryfast"}
        for frame in frames:
            video_frame = av.VideoFrame.from_ndarray(
                np.ascontiguousarray(frame[:height, :width]), format="rgb24"
            )
            container.mux(stream.encode(video_frame))
        container.mux(stream.encode())
    return path
