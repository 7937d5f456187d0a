"""H.264 video through PyAV (OpenCV's writer has no H.264 here)."""

from __future__ import annotations

from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path

import numpy as np

from .fileio import atomic_path

# Fixed encoder threads: x264 output then depends only on the frames, not on the machine.
ENCODER_OPTIONS = {"crf": "16", "preset": "medium", "threads": "2"}


def write_video(path: Path, frames: Iterable[np.ndarray], frame_rate: float) -> int:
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


def read_frames(path: Path, stride: int = 1) -> Iterable[tuple[int, np.ndarray]]:
    """(index, RGB uint8 frame) for every `stride`-th frame of a video."""
    import av

    with av.open(str(path)) as container:
        for k, frame in enumerate(container.decode(video=0)):
            if k % stride == 0:
                yield k, frame.to_ndarray(format="rgb24")


def count_frames(path: Path) -> int:
    import av

    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))
