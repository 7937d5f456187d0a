"""observed/video.mp4: H.264 (yuv420p) through PyAV; OpenCV's writer has no H.264 here.

Decoding turns 4:2:0 frames into RGB with the chroma interpolated (bilinear, centre-sited
as the encoder's 2×2 averaging left it), not replicated over 2×2 pixels as swscale's
unscaled converter does: a colour edge (a red laser stripe, a stripe's end at a hole)
would otherwise land on the chroma grid, a pixel either way.
"""

from __future__ import annotations

from collections.abc import Container, Iterator
from fractions import Fraction
from pathlib import Path

import cv2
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
                yield index, t, frame_rgb(frame)
        except av.error.FFmpegError as exc:
            raise InputError(f"{path}: corrupt video after {count} frames ({exc})") from None


# BT.601 (swscale's default, which the simulator's encoder used) from Y'CbCr to R'G'B':
# rows R, G, B of (Y, Cb, Cr); video range (Y 16-235, C 16-240) and full range ("yuvj").
_VIDEO_RANGE = np.array(
    [[255 / 219, 0.0, 1.596027], [255 / 219, -0.391762, -0.812968], [255 / 219, 2.017232, 0.0]]
)
_FULL_RANGE = np.array([[1.0, 0.0, 1.402], [1.0, -0.344136, -0.714136], [1.0, 1.772, 0.0]])


def yuv420_to_rgb(y: np.ndarray, u: np.ndarray, v: np.ndarray, full_range: bool) -> np.ndarray:
    """RGB uint8 (H, W, 3) from 8-bit 4:2:0 planes, chroma upsampled bilinearly with
    centre siting (OpenCV's resize convention) before the BT.601 matrix."""
    h, w = y.shape
    up = [cv2.resize(c, (w, h), interpolation=cv2.INTER_LINEAR) for c in (u, v)]
    m = _FULL_RANGE if full_range else _VIDEO_RANGE
    offset = -m @ np.array([0.0 if full_range else 16.0, 128.0, 128.0])
    return cv2.transform(cv2.merge([y, *up]), np.hstack([m, offset[:, None]]))


def frame_rgb(frame) -> np.ndarray:
    """A decoded PyAV frame as RGB uint8 (H, W, 3); 4:2:0 with interpolated chroma."""
    name = frame.format.name
    if name not in ("yuv420p", "yuvj420p"):
        return frame.to_ndarray(format="rgb24")
    planes = [
        np.frombuffer(p, np.uint8).reshape(p.height, p.line_size)[:, : p.width]
        for p in frame.planes
    ]
    full = name == "yuvj420p" or getattr(frame, "color_range", 0) == 2
    return yuv420_to_rgb(*planes, full_range=full)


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
