"""Cutting an episode into chunks and turning each into K JPEG images for the VLM (paper III-C).

Owns the chunk arithmetic (T frames per chunk, an optional stride, K frames sampled uniformly),
the frame → chunk assignment that spreads chunk answers back onto frames, and the image side of a
request. It must not know prompts, backends or datasets: it works on arrays.
"""

import io
from dataclasses import dataclass

import numpy as np
from PIL import Image

from selvla.core.constants import VIEWS
from selvla.core.errors import InvalidValueError, check_name


@dataclass(frozen=True)
class ChunkConfig:
    """How an episode becomes VLM requests.

    Attributes:
        frames_per_chunk: T, frames a chunk spans (paper: 30, i.e. 2 s at 15 Hz).
        samples_per_chunk: K, frames sampled uniformly from a chunk (paper: 10).
        stride: frames between chunk starts; None = T (no overlap). A stride below T gives
            overlapping chunks and finer phase boundaries at T/stride times the requests.
        views: cameras shown side by side in each sampled image (default wrist and external).
        jpeg_quality: 1..95, PIL's JPEG quality.
        image_height: resize each tiled image to this height (keeping aspect), None = native.
            Small simulator frames (64 px) are enlarged so a VLM's patching sees detail.
    """

    frames_per_chunk: int = 30
    samples_per_chunk: int = 10
    stride: int | None = None
    views: tuple[str, ...] = ("wrist", "external")
    jpeg_quality: int = 90
    image_height: int | None = None

    def __post_init__(self) -> None:
        if self.frames_per_chunk < 1:
            raise InvalidValueError(f"frames_per_chunk must be ≥ 1, got {self.frames_per_chunk}")
        if not 1 <= self.samples_per_chunk <= self.frames_per_chunk:
            raise InvalidValueError(
                f"samples_per_chunk must lie in [1, frames_per_chunk={self.frames_per_chunk}], "
                f"got {self.samples_per_chunk}"
            )
        if self.stride is not None and not 1 <= self.stride <= self.frames_per_chunk:
            raise InvalidValueError(
                f"stride must lie in [1, frames_per_chunk={self.frames_per_chunk}] or be None, "
                f"got {self.stride}"
            )
        if not self.views:
            raise InvalidValueError("views must name at least one camera")
        for view in self.views:
            check_name("view", view, VIEWS)
        if not 1 <= self.jpeg_quality <= 95:
            raise InvalidValueError(f"jpeg_quality must lie in [1, 95], got {self.jpeg_quality}")
        if self.image_height is not None and self.image_height < 16:
            raise InvalidValueError(f"image_height must be ≥ 16 or None, got {self.image_height}")

    @property
    def step(self) -> int:
        return self.stride or self.frames_per_chunk


def chunk_bounds(length: int, config: ChunkConfig) -> list[tuple[int, int]]:
    """Half-open frame ranges [start, end) of the chunks of an episode of `length` frames.

    Chunks start every `stride` frames and span T frames, clipped at the end. Once a chunk reaches
    the last frame no further chunk starts. A trailing chunk shorter than K frames is merged into
    the one before, so every chunk has K distinct frames to sample (when the episode has).
    """
    if length < 0:
        raise InvalidValueError(f"episode length must be ≥ 0, got {length}")
    bounds: list[tuple[int, int]] = []
    start = 0
    while start < length:
        end = min(start + config.frames_per_chunk, length)
        bounds.append((start, end))
        if end == length:
            break
        start += config.step
    if len(bounds) > 1 and bounds[-1][1] - bounds[-1][0] < config.samples_per_chunk:
        tail_end = bounds.pop()[1]
        bounds[-1] = (bounds[-1][0], tail_end)
    return bounds


def sample_indices(start: int, end: int, k: int) -> np.ndarray:
    """K frame indices spread uniformly over [start, end), first and last frame included.

    A chunk shorter than K frames gives each of its frames once (no duplicates to pay for).
    """
    if end <= start:
        raise InvalidValueError(f"empty chunk [{start}, {end})")
    n = end - start
    if n <= k:
        return np.arange(start, end, dtype=np.int64)
    return np.round(np.linspace(start, end - 1, k)).astype(np.int64)


def frame_to_chunk(length: int, bounds: list[tuple[int, int]]) -> np.ndarray:
    """For every frame, the chunk whose answer labels it: int64[T].

    Among the chunks covering a frame the one whose centre is nearest wins (ties → the later
    chunk, whose answer has seen more history); without overlap that is the covering chunk.
    """
    owner = np.full(length, -1, np.int64)
    best = np.full(length, np.inf)
    frames = np.arange(length)
    for c, (start, end) in enumerate(bounds):
        centre = (start + end - 1) / 2
        span = slice(start, end)
        distance = np.abs(frames[span] - centre)
        better = distance <= best[span]
        owner[span] = np.where(better, c, owner[span])
        best[span] = np.where(better, distance, best[span])
    if length and owner.min() < 0:
        raise InvalidValueError("chunk bounds do not cover every frame")
    return owner


def tile_views(frames: list[np.ndarray]) -> np.ndarray:
    """Views of one instant side by side: V × uint8[H, W_v, 3] → uint8[H, ΣW_v, 3]."""
    heights = {f.shape[0] for f in frames}
    if len(heights) != 1:
        raise InvalidValueError(f"views to tile must share their height, got {sorted(heights)}")
    return np.concatenate(frames, axis=1)


def encode_jpeg(image: np.ndarray, quality: int = 90, height: int | None = None) -> bytes:
    """uint8[H, W, 3] → JPEG bytes, optionally resized to `height` (bilinear, aspect kept)."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise InvalidValueError(
            f"expected an image uint8[H, W, 3], got {image.dtype}{list(image.shape)}"
        )
    picture = Image.fromarray(image)
    if height is not None and height != image.shape[0]:
        width = round(image.shape[1] * height / image.shape[0])
        picture = picture.resize((width, height), Image.Resampling.BILINEAR)
    buffer = io.BytesIO()
    picture.save(buffer, format="JPEG", quality=quality)
    return buffer.getvalue()


@dataclass(frozen=True)
class ChunkInput:
    """What one chunk contributes to its request, before the history-dependent prompt.

    Attributes:
        episode_index, chunk_index: where the chunk lies.
        start, end: frame range [start, end).
        frames: the K sampled frame indices.
        images: K JPEG images, views side by side (empty for backends that need no pixels).
        gripper: the gripper entry of the state at the K sampled frames.
    """

    episode_index: int
    chunk_index: int
    start: int
    end: int
    frames: tuple[int, ...]
    images: tuple[bytes, ...]
    gripper: tuple[float, ...]


def build_chunk_inputs(
    episode_index: int,
    length: int,
    gripper: np.ndarray,
    config: ChunkConfig,
    frames: dict[str, np.ndarray] | None = None,
) -> list[ChunkInput]:
    """All chunks of one episode.

    Args:
        episode_index: the dataset's episode index.
        length: T_ep, frames in the episode.
        gripper: float[T_ep], the gripper entry of `observation.state`.
        config: chunking.
        frames: view → uint8[T_ep, H, W, 3] for every view in `config.views`; None skips images.
    """
    gripper = np.asarray(gripper, np.float64)
    if gripper.shape != (length,):
        raise InvalidValueError(f"gripper must be float[{length}], got {list(gripper.shape)}")
    if frames is not None:
        for view in config.views:
            if view not in frames:
                raise InvalidValueError(f"episode {episode_index}: no frames for view {view!r}")
            if len(frames[view]) != length:
                raise InvalidValueError(
                    f"episode {episode_index}: view {view!r} has {len(frames[view])} frames, "
                    f"expected {length}"
                )
    inputs = []
    for c, (start, end) in enumerate(chunk_bounds(length, config)):
        picks = sample_indices(start, end, config.samples_per_chunk)
        images: tuple[bytes, ...] = ()
        if frames is not None:
            images = tuple(
                encode_jpeg(
                    tile_views([frames[v][i] for v in config.views]),
                    config.jpeg_quality,
                    config.image_height,
                )
                for i in picks
            )
        inputs.append(
            ChunkInput(
                episode_index=episode_index,
                chunk_index=c,
                start=start,
                end=end,
                frames=tuple(int(i) for i in picks),
                images=images,
                gripper=tuple(round(float(gripper[i]), 3) for i in picks),
            )
        )
    return inputs
