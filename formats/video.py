"""observed/video.mp4: H.264 (yuv420p) through PyAV; OpenCV's writer has no H.264 here."""

from __future__ import annotations

from collections.abc import Container, Iterator
from fractions import Fraction
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import atomic_path

# Fixed encoder threads: x264 output then depends only on the frames, not on the machine.
ENCODER_OPTIONS = {"crf": "16", "preset": "medium", "threads": "2"}


def write_video(path: Path, frames: Iterator[np.ndarray], frame_rate: float) -> int:
    """Encode RGB uint8 frames (H, W, 3) as H.264/yuv420p MP4; returns the frame count."""
    import av

    rate = Fraction(frame_rate).limit_denominator(1001)
    count = 0
    with atomic_path(path) as tmp, av.open(str(tmp), mode="w", format="mp4") as container:
        stream = None
        for frame in frames:
            if stream is None:
                stream = container.add_stream("libx264", rate=rate)
                stream.height, stream.width = frame.shape[:2]
                stream.pix_fmt = "yuv420p"
                stream.options = dict(ENCODER_OPTIONS)
            vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
            container.mux(stream.encode(vf))
            count += 1
        if stream is not None:
            container.mux(stream.encode())
    return count


def frame_rate(path: Path) -> float:
    """The video's frame rate (frames per second)."""

    with _open(path) as container:
        stream = container.streams.video[0]
        return float(stream.average_rate or stream.base_rate or 30)


def read_frames(
    path: Path, stride: int = 1, only: Container[int] | None = None
) -> Iterator[tuple[int, float | None, np.ndarray]]:
    """(index, time in s or None, RGB uint8 frame) of every `stride`-th frame, or of the
    frames whose index is in `only`; InputError when the video breaks off."""
    import av

    count = 0
    with _open(path) as container:
        try:
            for index, frame in enumerate(container.decode(video=0)):
                if index % stride or (only is not None and index not in only):
                    continue
                count += 1
                t = float(frame.time) if frame.time is not None else None
                yield index, t, frame.to_ndarray(format="rgb24")
        except av.error.FFmpegError as exc:
            raise InputError(f"{path}: corrupt video after {count} frames ({exc})") from None


def count_frames(path: Path) -> int:

    with _open(path) as container:
        return sum(1 for _ in container.decode(video=0))


def check_video(path: Path) -> tuple[int, int]:
    """The video, checked to open and decode its first frame; that frame's (width, height)."""
    import av

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: missing (expected the inspection video)")
    try:
        with av.open(str(path)) as container:
            frame = next(container.decode(video=0))
    except (av.error.FFmpegError, StopIteration, IndexError, OSError) as exc:
        raise InputError(f"{path}: not a readable video ({type(exc).__name__})") from None
    return frame.width, frame.height


def _open(path: Path):
    import av

    try:
        return av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise InputError(f"{path}: not a readable video ({type(exc).__name__})") from None
