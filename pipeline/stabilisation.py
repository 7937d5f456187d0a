"""Video stabilisation's math (VidStab's recipe; the stage is pipeline/stabilise.py):
frame-to-frame similarities from tracked corners, the smoothed path, the warps, and
points through a warp. Warps are 3 × 3, original OpenCV pixel → stabilised OpenCV pixel."""

from __future__ import annotations

import math

import cv2
import numpy as np


def similarity(dx: float, dy: float, angle: float, scale: float = 1.0) -> np.ndarray:
    """3 × 3: zoom by `scale` and turn by `angle` (rad) about the origin, then shift."""
    c, s = scale * math.cos(angle), scale * math.sin(angle)
    return np.array([[c, -s, dx], [s, c, dy], [0.0, 0.0, 1.0]])


def frame_motion(
    prev: np.ndarray,
    grey: np.ndarray,
    mask: np.ndarray | None = None,
    corners: int = 400,
    quality: float = 0.01,
) -> tuple[np.ndarray, int]:
    """(dx, dy, angle, log-scale) of the similarity taking `prev` to `grey` (two grey
    uint8 frames), about the image centre, and how many tracks supported it; zeros when
    it cannot be found."""
    pts = cv2.goodFeaturesToTrack(prev, corners, quality, 7, mask=mask)
    if pts is None or len(pts) < 8:
        return np.zeros(4), 0
    nxt, status, _ = cv2.calcOpticalFlowPyrLK(prev, grey, pts, None)
    good = status.ravel() == 1
    if good.sum() < 8:
        return np.zeros(4), 0
    # About the centre: a forward-moving camera's zoom must not turn into a shift.
    centre = np.array([(prev.shape[1] - 1) / 2, (prev.shape[0] - 1) / 2], np.float32)
    m, inliers = cv2.estimateAffinePartial2D(
        pts[good] - centre, nxt[good] - centre, method=cv2.RANSAC
    )
    if m is None:
        return np.zeros(4), 0
    scale = math.hypot(m[0, 0], m[1, 0])
    motion = np.array([m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0]), math.log(scale)])
    return motion, int(inliers.sum())


def moving_average(path: np.ndarray, radius: int) -> np.ndarray:
    """Each row averaged with `radius` rows each side (the ends padded by reflection)."""
    padded = np.pad(path, ((radius, radius), (0, 0)), mode="reflect" if len(path) > 1 else "edge")
    kernel = np.ones(2 * radius + 1) / (2 * radius + 1)
    return np.stack(
        [np.convolve(padded[:, j], kernel, mode="valid") for j in range(path.shape[1])], 1
    )


def stabilising_warps(
    motions: np.ndarray, radius: int, size: tuple[int, int], zoom: float = 1.0
) -> list[np.ndarray]:
    """Per frame, the 3 × 3 warp (original → stabilised OpenCV pixels) from the motions
    between consecutive frames about the image centre ((n - 1, 4): dx, dy, angle,
    log-scale): the smoothed path of shift and turn minus the actual one, as VidStab
    (the scale is left alone: a camera moving along the pipe zooms, and that is its
    motion, not shake), then `zoom`, all about the centre of the image of `size` (w, h)."""
    steps = np.asarray(motions, float).reshape(-1, 4)[:, :3]
    path = np.vstack([np.zeros(3), np.cumsum(steps, 0)])
    correction = moving_average(path, radius) - path
    w, h = size
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    to_centre, back = similarity(*-centre, 0.0), similarity(*centre, 0.0)
    return [
        back @ similarity(0.0, 0.0, 0.0, zoom) @ similarity(dx, dy, angle) @ to_centre
        for dx, dy, angle in correction
    ]


def apply_warp(points: np.ndarray, warp: np.ndarray) -> np.ndarray:
    """(N, 2) pixel positions through a 3 × 3 warp."""
    h = np.c_[points, np.ones(len(points))] @ warp.T
    return h[:, :2] / h[:, 2:3]
