"""Camera calibration metrics: a camera.json (COLMAP model) against the true camera.

Pure functions on camera dicts ({model, width, height, params}); pycolmap's `Camera` is
the projection (its `cam_ray_from_img` and `img_from_cam`), as everywhere on the
pipeline side. The worst displacement is that of the true camera's rays: a dense grid of
pixels of the valid image is unprojected with the true camera and projected with the
other one; the largest distance between where they land and where they started is what
the other camera gets wrong anywhere in the image.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from formats.observed import camera_from_json

# Parameter indices of the focal lengths and the principal point, by COLMAP model.
FOCAL = {"PINHOLE": (0, 1), "OPENCV": (0, 1), "OPENCV_FISHEYE": (0, 1), "SIMPLE_RADIAL": (0, 0)}
PRINCIPAL = {
    "PINHOLE": (2, 3),
    "OPENCV": (2, 3),
    "OPENCV_FISHEYE": (2, 3),
    "SIMPLE_RADIAL": (1, 2),
}
# pycolmap's fisheye projects through the z = 1 plane: rays at or past 90° do not come back.
FISHEYE_THETA_LIMIT = math.radians(89.5)
GRID_SAMPLES = 256
ROUND_TRIP_PX = 1e-3  # grid points along the image's longer side


def focal_error(found: dict[str, Any], true: dict[str, Any]) -> float | None:
    """The larger relative error of fx and fy; None for a model without a focal length."""
    if found["model"] not in FOCAL or true["model"] not in FOCAL:
        return None
    errs = [
        abs(found["params"][i] - true["params"][j]) / true["params"][j]
        for i, j in zip(FOCAL[found["model"]], FOCAL[true["model"]], strict=True)
    ]
    return float(max(errs))


def principal_point_error(found: dict[str, Any], true: dict[str, Any]) -> float | None:
    """Distance of the principal points (pixels); None for a model without one."""
    if found["model"] not in PRINCIPAL or true["model"] not in PRINCIPAL:
        return None
    a = [found["params"][i] for i in PRINCIPAL[found["model"]]]
    b = [true["params"][i] for i in PRINCIPAL[true["model"]]]
    return float(math.hypot(a[0] - b[0], a[1] - b[1]))


def image_circle_theta(true: dict[str, Any]) -> float:
    """A fisheye's valid half-angle when none is given: the largest circle about the
    principal point that fits in the image (the simulator's fisheye fits its image
    circle to the shorter side), as an angle of the camera's rays, below 90°."""
    cam = camera_from_json(true, "the true camera")
    cx, cy = cam.principal_point_x, cam.principal_point_y
    r = min(cx, cy, cam.width - cx, cam.height - cy)
    edge = np.array([[cx + r, cy], [cx - r, cy], [cx, cy + r], [cx, cy - r]], float)
    rays = np.asarray(cam.cam_ray_from_img(edge), float)
    theta = np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2])
    return float(min(np.nanmin(theta), FISHEYE_THETA_LIMIT))


def pixel_grid(width: int, height: int, samples: int = GRID_SAMPLES) -> np.ndarray:
    """(N, 2) pixel positions covering the whole image, corners and edges included."""
    step = max(width, height) / samples
    u = np.linspace(0.0, width, max(2, round(width / step) + 1))
    v = np.linspace(0.0, height, max(2, round(height / step) + 1))
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], 1)


def displacement(
    found: dict[str, Any],
    true: dict[str, Any],
    max_theta: float | None = None,
    samples: int = GRID_SAMPLES,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Per grid pixel of the valid image, how far `found` puts the ray the true camera
    sees there (pixels); with what was sampled. Valid: inside the image, and for a
    fisheye within `max_theta` of the axis (default: image_circle_theta)."""
    if (found["width"], found["height"]) != (true["width"], true["height"]):
        raise ValueError(
            f"a {found['width']}×{found['height']} camera against a "
            f"{true['width']}×{true['height']} true one"
        )
    a = camera_from_json(found, "the camera scored")
    b = camera_from_json(true, "the true camera")
    pix = pixel_grid(int(true["width"]), int(true["height"]), samples)
    rays = np.asarray(b.cam_ray_from_img(pix), float)
    ok = np.isfinite(rays).all(1)
    # A pixel whose ray the true camera does not project back onto it lies past the
    # model's invertible range (pycolmap's fisheye beyond 90°): not part of the image.
    again = np.full_like(pix, np.nan)
    again[ok] = np.asarray(b.img_from_cam(rays[ok]), float).reshape(-1, 2)
    with np.errstate(invalid="ignore"):
        ok &= np.linalg.norm(again - pix, axis=1) < ROUND_TRIP_PX
    params: dict[str, Any] = {"grid_step_px": max(true["width"], true["height"]) / samples}
    if true["model"] == "OPENCV_FISHEYE":
        theta_max = image_circle_theta(true) if max_theta is None else max_theta
        theta_max = min(theta_max, FISHEYE_THETA_LIMIT)
        theta = np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2])
        ok &= theta <= theta_max
        params["max_theta_rad"] = theta_max
    elif true["model"] == "PINHOLE":
        ok &= rays[:, 2] > 0
    back = np.full_like(pix, np.nan)
    if ok.any():
        back[ok] = np.asarray(a.img_from_cam(rays[ok]), float).reshape(-1, 2)
    d = np.linalg.norm(back - pix, axis=1)[ok]
    params["pixels"] = int(ok.sum())
    params["unprojectable"] = int(np.count_nonzero(~np.isfinite(d)))
    return d, params


def max_displacement_px(
    found: dict[str, Any],
    true: dict[str, Any],
    max_theta: float | None = None,
    samples: int = GRID_SAMPLES,
) -> tuple[float, dict[str, Any]]:
    """The worst displacement over the valid image (pixels; NaN where nothing of the
    image can be sampled) and its parameters: the median, and how many rays the true
    camera sees that `found` cannot project at all (`unprojectable`, left out of both)."""
    d, params = displacement(found, true, max_theta, samples)
    d = d[np.isfinite(d)]
    if not len(d):
        return math.nan, params
    params["median_px"] = float(np.median(d))
    return float(d.max()), params
