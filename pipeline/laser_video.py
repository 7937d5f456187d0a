"""Reading laser rings out of a video: the shared loop of the laser stages (not a stage).

The ring of every frame is extracted with laser_geometry.extract_ring along one radial
scan; frames are decoded by PyAV and extracted by a small thread pool (OpenCV and most
of NumPy release the GIL), in video order.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from formats.threads import ordered_map
from formats.video import read_frames

from .laser_geometry import RadialScan, RingConf, extract_ring


def video_rings(
    video: Path, scan: RadialScan, conf: RingConf, threads: int = 2
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, stripe radius per scan line (K,), NaN where none) for every frame."""

    def ring(frame):
        return frame[0], extract_ring(frame[2], scan, conf)

    yield from ordered_map(ring, read_frames(video), threads)
