"""COLMAP's EQUIRECTANGULAR projection, written out, and perspective views cut from a
panorama by remap tables (pure math; the reproject and dense stages both cut views).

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


def pinhole(size: int, fov_deg: float) -> pycolmap.Camera:
    f = size / 2 / math.tan(math.radians(fov_deg) / 2)
    return pycolmap.Camera(
        model="PINHOLE", width=size, height=size, params=[f, f, size / 2, size / 2]
    )


def view_maps(
    pano: pycolmap.Camera, view: pycolmap.Camera, view_from_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap tables (float32): for each view pixel, where it lies in the panorama."""
    v, u = np.mgrid[0 : view.height, 0 : view.width] + 0.5
    rays = view.cam_from_img(np.stack([u.ravel(), v.ravel()], 1))  # normalised (x, y)
    dirs = np.c_[rays, np.ones(len(rays))] @ view_from_cam  # into the panorama camera
    uv = equirect_pixels(pano, dirs)
    # cv2.remap samples pixel centres at integers: shift by half a pixel.
    mx = (uv[:, 0] - 0.5).reshape(view.height, view.width).astype(np.float32)
    my = (uv[:, 1] - 0.5).reshape(view.height, view.width).astype(np.float32)
    return mx, my


PAD = 2  # columns wrapped around the seam on either side before remapping


def remap_tables(maps: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, tuple]:
    """The float maps as OpenCV's fixed-point tables (1/32 px), shifted for the padding:
    about twice as fast to apply."""
    import cv2

    return {n: cv2.convertMaps(mx + PAD, my, cv2.CV_16SC2) for n, (mx, my) in maps.items()}


def equirect_to_views(image: np.ndarray, tables: dict[str, tuple]) -> dict[str, np.ndarray]:
    """The views of one panorama (tables from remap_tables); columns wrap around the
    seam, rows clamp at the poles."""
    import cv2

    wrapped = cv2.copyMakeBorder(image, 0, 0, PAD, PAD, cv2.BORDER_WRAP)
    return {
        name: cv2.remap(wrapped, xy, frac, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        for name, (xy, frac) in tables.items()
    }
