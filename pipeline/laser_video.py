"""Reading laser rings out of a video: the shared loop of the laser stages (not a stage).

The ring of every frame is extracted with laser_geometry.extract_ring along one radial
scan; frames are decoded by PyAV and extracted by a small thread pool (OpenCV and most
of NumPy release the GIL), in video order.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from formats.video import read_frames

from .laser_geometry import RadialScan, RingConf, extract_ring


def video_rings(
    video: Path, scan: RadialScan, conf: RingConf, threads: int = 2
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, stripe radius per scan line (K,), NaN where none) for every frame."""
    with ThreadPoolExecutor(max(1, threads)) as pool:
        pending: list = []
        for index, _, image in read_frames(video):
            pending.append((index, pool.submit(extract_ring, image, scan, conf)))
            if len(pending) >= 4 * threads:
                k, fut = pending.pop(0)
                yield k, fut.result()
        for k, fut in pending:
            yield k, fut.result()
