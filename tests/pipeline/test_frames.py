"""The frames stage's keyframes by apparent motion, on a texture slid across the image."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.frames import Conf, apparent_motion, motion_keyframes, track_corners


def texture(seed: int = 0, size: int = 400) -> np.ndarray:
    import cv2

    noise = np.random.default_rng(seed).random((size // 8, size // 8)) * 255
    return cv2.resize(noise.astype(np.uint8), (size, size), interpolation=cv2.INTER_CUBIC)


def slid(grey: np.ndarray, dx: float) -> np.ndarray:
    """The 200 × 200 window of `grey` dx pixels to the right, as an RGB frame."""
    import cv2

    m = np.float32([[1, 0, 100 + dx], [0, 1, 100]])
    window = cv2.warpAffine(grey, m, (200, 200), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    return np.repeat(window[..., None], 3, axis=2)


def test_apparent_motion_measures_a_known_shift():
    wall = texture()
    a, b = slid(wall, 0)[..., 0], slid(wall, 6.5)[..., 0]
    shift, tracked = apparent_motion(track_corners(a), a, b)
    assert shift == pytest.approx(6.5, abs=0.3)
    assert tracked > 0.8


def test_motion_keyframes_follow_the_distance_moved_not_the_frame_count():
    wall = texture()
    # 2 px a frame for 20 frames, then a pause of 20 frames, then 4 px a frame.
    x = np.concatenate([np.arange(20) * 2.0, np.full(20, 38.0), 38 + np.arange(1, 11) * 4.0])
    frames = [(k, k / 30, slid(wall, dx)) for k, dx in enumerate(x)]
    kept = [k for k, _, _ in motion_keyframes(iter(frames), Conf(stride=1, keyframes="motion"))]
    gaps = np.diff(x[kept])
    assert kept[0] == 0 and kept[-1] == len(x) - 1
    assert all(g >= 12 - 1e-6 for g in gaps[:-1])  # each kept frame 12 px on (motion_px)
    assert all(g <= 16 + 1 for g in gaps)  # and no more than one frame's motion beyond
    assert not set(kept) & set(range(21, 39))  # nothing kept while the probe paused
