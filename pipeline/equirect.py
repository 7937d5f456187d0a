"""COLMAP's EQUIRECTANGULAR projection, written out (pure math).

pycolmap's img_from_cam gives NaN behind the camera (z < 0), which a 360° camera sees;
this agrees with pycolmap in front (tests).
"""

from __future__ import annotations

import math

import numpy as np
import pycolmap


def equirect_pixels(pano: pycolmap.Camera, dirs: np.ndarray) -> np.ndarray:
    """Directions (N, 3) in the panorama camera's frame (x right, y down, z at the image
    centre) → pixels (N, 2)."""
    x, y, z = dirs.T
    lon = np.arctan2(x, z)
    lat = np.arcsin(np.clip(y / np.linalg.norm(dirs, axis=1), -1, 1))
    return np.stack(
        [pano.width * (0.5 + lon / (2 * math.pi)), pano.height * (0.5 + lat / math.pi)], 1
    )
