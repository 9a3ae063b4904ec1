"""Camera streams as MP4 files through PyAV: encode an episode, concatenate episodes, decode a file.

Owns codecs, timestamps and the errors of broken video files. Knows nothing of datasets, episodes
metadata or torch: callers pass frames and paths and get frames back.
"""

from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np

from selvla.core.atomic import atomic_path
from selvla.core.errors import DatasetError
from selvla.data.layout import VideoCodec


def encode_frames(path: Path, frames: np.ndarray, fps: int, codec: VideoCodec) -> None:
    """Write frames uint8[T, H, W, 3] (RGB) as one MP4 stream at `fps`, atomically."""
    _, height, width, _ = frames.shape
    with atomic_path(path) as tmp, av.open(str(tmp), "w", format="mp4") as container:
        stream: Any = container.add_stream(codec.encoder, rate=fps, options=dict(codec.options))
        stream.width, stream.height, stream.pix_fmt = width, height, codec.pix_fmt
        for frame in frames:
            video_frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), "rgb24")
            container.mux(stream.encode(video_frame))
        container.mux(stream.encode(None))


def concatenate(segments: list[Path], path: Path, fps: int) -> list[tuple[float, float]]:
    """Join MP4 segments of one codec into `path` by packet copy (no re-encoding), atomically.

    Returns each segment's (from_timestamp, to_timestamp) in seconds within the joined file.
    Segment k starts where segment k-1 ends, so timestamps are frame counts over `fps`.
    """
    spans = []
    with atomic_path(path) as tmp, av.open(str(tmp), "w", format="mp4") as out:
        out_stream = None
        start_frames = 0
        for segment in segments:
            with _open(segment) as container:
                stream = container.streams.video[0]
                if out_stream is None:
                    out_stream = out.add_stream_from_template(stream)
                time_base = stream.time_base
                assert time_base is not None
                offset = int(Fraction(start_frames, fps) / time_base)
                count = 0
                try:
                    for packet in container.demux(stream):
                        if packet.dts is None:  # the demuxer's end-of-stream marker
                            continue
                        packet.pts = (packet.pts or 0) + offset
                        packet.dts += offset
                        packet.stream = out_stream
                        out.mux(packet)
                        count += 1
                except av.FFmpegError as error:
                    raise DatasetError(f"{segment}: unreadable video segment ({error})") from error
            spans.append((start_frames / fps, (start_frames + count) / fps))
            start_frames += count
    return spans


def decode(path: Path, fps: int) -> np.ndarray:
    """All frames of the first video stream as uint8[N, H, W, 3], placed by their timestamps.

    A frame at time t lands at index round(t · fps). A gap, a file not starting at t = 0 or a
    corrupt file is an error naming the file, never a zero-filled frame.
    """
    frames: list[np.ndarray] = []
    indices: list[int] = []
    with _open(path) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        try:
            for frame in container.decode(stream):
                time = frame.time if frame.time is not None else len(frames) / fps
                indices.append(round(time * fps))
                frames.append(frame.to_ndarray(format="rgb24"))
        except av.FFmpegError as error:
            raise DatasetError(f"{path}: video is truncated or corrupt ({error})") from error
    if not frames:
        raise DatasetError(f"{path}: video holds no frames")
    order = np.argsort(indices, kind="stable")
    sorted_indices = np.asarray(indices)[order]
    if sorted_indices[0] != 0:
        raise DatasetError(f"{path}: first frame is at frame {sorted_indices[0]}, expected 0")
    gaps = np.flatnonzero(np.diff(sorted_indices) != 1)
    if len(gaps):
        raise DatasetError(
            f"{path}: frame timestamps are not contiguous at {fps} fps "
            f"(after frame {sorted_indices[gaps[0]]})"
        )
    return np.stack([frames[i] for i in order])


def probe_frame_count(path: Path) -> int:
    """Number of video frames the container header announces (0 when it does not say)."""
    with _open(path) as container:
        return int(container.streams.video[0].frames)


def _open(path: Path) -> av.container.InputContainer:
    if not path.is_file():
        raise DatasetError(f"{path}: video file is missing")
    try:
        return av.open(str(path))
    except av.FFmpegError as error:
        raise DatasetError(f"{path}: not a readable video file ({error})") from error
