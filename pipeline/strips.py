"""Unwrapped strips: one frame resampled onto the fitted wall's (s, θ) grid (001, section 4).

Pure math, no file I/O; the unwrap stage plans the strips and the stitch stage makes and
blends them. Each pixel of a blank (s, θ) strip is a point on the fitted wall; it is
projected into the frame with the camera model and pose, and takes the colour found
there. Each strip pixel also gets the blending weight of the frame pixel it came from
(001, Fig. 7), kept in the alpha channel as 001 keeps it in the transparency layer:
`weight` "strip" is a tent along the strip, 1 in the middle of its s range and 0 at the
camera's cross-section and at its far end; `weight` "image" is the frame pixel's distance
from the principal point, 1 at the centre falling to 0 at the edge. Pixels the frame does
not see weigh 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import pycolmap

from .pipe_model import PipeModel


def image_weight(camera: pycolmap.Camera, mask: np.ndarray | None, radial: bool = True):
    """Weight over the frame: 1 at the principal point falling to 0 at the image's edge
    (`radial`), else 1 wherever the frame shows anything; 0 outside the mask."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width] + 0.5
    r = np.hypot(u - camera.principal_point_x, v - camera.principal_point_y)
    lit = np.ones_like(r, bool) if mask is None else mask > 0
    if not radial:
        return lit.astype(np.float32)
    edge = r[lit].max() if lit.any() else r.max()
    return np.where(lit, np.clip(1.0 - r / edge, 0.0, 1.0), 0.0).astype(np.float32)


def strip_weight(rows: int, peak: float = 0.5) -> np.ndarray:
    """Tent over a strip's rows: 0 at both ends, 1 at the fraction `peak` of its length
    (0.5: the middle, as 001)."""
    t = (np.arange(rows) + 0.5) / rows
    return np.minimum(t / peak, (1.0 - t) / (1.0 - peak)).clip(0, 1).astype(np.float32)


def strip_rows(s_cam: float, near: float, ahead: float, px_per_m: float) -> tuple[int, int]:
    """Rows [i0, i1) of the global (s, θ) grid (row i at s = (i + 0.5) / px) a strip spans."""
    return int(math.floor((s_cam + near) * px_per_m)), int(math.ceil((s_cam + ahead) * px_per_m))


def unwrap_maps(
    model: PipeModel,
    camera: pycolmap.Camera,
    cam_from_world: np.ndarray,
    rows: tuple[int, int],
    width_px: int,
    px_per_m: float,
    step: int,
    shift: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Frame coordinates (map_x, map_y) of every strip pixel, plus `shift`; NaN where not
    visible."""
    i0, i1 = rows
    # Coarse grid, projected exactly, then interpolated to every pixel.
    ri = np.arange(i0, i1 + step, step, dtype=np.float64)
    ci = np.arange(0, width_px + step, step, dtype=np.float64)
    s = (ri + 0.5) / px_per_m
    f = (ci + 0.5) / width_px
    world = model.wall_points(s, f).reshape(-1, 3)
    cam = world @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
    uv = camera.img_from_cam(cam)  # NaN behind perspective and fisheye cameras
    shape = (len(ri), len(ci))
    coarse_x = (uv[:, 0] + shift).reshape(shape).astype(np.float32)
    coarse_y = (uv[:, 1] + shift).reshape(shape).astype(np.float32)
    # Every strip pixel (x, y) is coarse sample (x / step, y / step): an affine warp, the
    # same bilinear interpolation as a remap but eight times cheaper.
    m = np.float32([[1 / step, 0, 0], [0, 1 / step, 0]])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    size = (width_px, i1 - i0)
    fine = [
        cv2.warpAffine(c, m, size, flags=flags, borderMode=cv2.BORDER_REPLICATE)
        for c in (coarse_x, coarse_y)
    ]
    return fine[0], fine[1]


def with_weight(image: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """The frame as RGBA, its blending weight (0..1) in the alpha channel."""
    return np.dstack([image[..., :3], np.round(weight * 255).astype(np.uint8)])


def unwrap_frame(rgba: np.ndarray, map_x: np.ndarray, map_y: np.ndarray) -> np.ndarray:
    """The RGBA frame resampled onto the strip (RGBA uint8, the weight in alpha).

    Strip pixels the frame does not see (NaN in the maps, or outside the image) come out
    transparent: zero weight.
    """
    # COLMAP puts pixel centres at +0.5, OpenCV at integers.
    return _remap(rgba, map_x - 0.5, map_y - 0.5)


def _remap(rgba: np.ndarray, map_x: np.ndarray, map_y: np.ndarray) -> np.ndarray:
    """Resampling at OpenCV pixel coordinates; outside the frame: transparent."""
    return cv2.remap(
        rgba, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )


@lru_cache(maxsize=8)
def _tent_image(rows: int, cols: int, peak: float) -> np.ndarray:
    """The tent as a uint8 image of a strip's size (cached: strips share their shape)."""
    tent = np.round(strip_weight(rows, peak) * 255).astype(np.uint8)
    return np.ascontiguousarray(np.broadcast_to(tent[:, None], (rows, cols)))


def with_tent(strip: np.ndarray, peak: float) -> np.ndarray:
    """The strip's alpha multiplied, in place, by the tent along its rows."""
    alpha = cv2.extractChannel(strip, 3)
    tent = _tent_image(len(strip), strip.shape[1], peak)
    cv2.insertChannel(cv2.multiply(alpha, tent, scale=1 / 255), strip, 3)
    return strip


@dataclass(frozen=True)
class StripMaker:
    """Everything a strip needs but the frame and its pose: the fitted pipe, the camera,
    the frame's weight (uint8, the mask applied), the grid and the weighting."""

    model: PipeModel
    camera: pycolmap.Camera
    frame_weight: np.ndarray
    width_px: int
    px_per_m: float
    grid_step: int
    tent_peak: float | None  # None: the image weight alone ("image")

    @classmethod
    def from_plan(
        cls, plan: dict, model: PipeModel, camera: pycolmap.Camera, mask: np.ndarray | None
    ) -> StripMaker:
        """The maker of an unwrap plan (unwrap.json's grid and weighting)."""
        weight = image_weight(camera, mask, radial=plan["weight"] == "image")
        return cls(
            model,
            camera,
            np.round(weight * 255).astype(np.uint8),
            int(plan["width_px"]),
            float(plan["px_per_m"]),
            int(plan["grid_step"]),
            float(plan["weight_peak"]) if plan["weight"] == "strip" else None,
        )

    def strip(self, image: np.ndarray, cam_from_world: np.ndarray, rows: tuple[int, int]):
        """The RGBA strip of rows [i0, i1) from one frame (RGB, or RGBA whose alpha may
        be overwritten) seen from its pose."""
        # The maps straight in OpenCV's pixel convention (unwrap_frame's shift, folded in).
        mx, my = unwrap_maps(
            self.model,
            self.camera,
            cam_from_world,
            rows,
            self.width_px,
            self.px_per_m,
            self.grid_step,
            shift=-0.5,
        )
        if image.shape[-1] == 4:
            rgba = image
        else:
            rgba = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2RGBA)
        cv2.insertChannel(self.frame_weight, rgba, 3)
        strip = _remap(rgba, mx, my)
        return strip if self.tent_peak is None else with_tent(strip, self.tent_peak)
