"""COLMAP camera models as pure functions: PINHOLE, OPENCV_FISHEYE, EQUIRECTANGULAR.

The same code runs on NumPy arrays (truth depth, tests) and on Dr.Jit arrays (the
Mitsuba sensor), through a tiny namespace `xp` of the math it needs. Pixel coordinates
are COLMAP's: the centre of the top-left pixel is (0.5, 0.5). Camera frame is OpenCV's:
x right, y down, z forward.

OPENCV_FISHEYE follows COLMAP: θ = angle from the optical axis, θd = θ(1 + k1θ² + k2θ⁴ +
k3θ⁶ + k4θ⁸), (u, v) = (fx·θd·x/r + cx, fy·θd·y/r + cy). COLMAP only projects points in
front of the camera (θ < 90°); past that we continue the same formula with θ =
atan2(r, z), which is how wide videoscope lenses (up to 200°) behave.

EQUIRECTANGULAR follows COLMAP: longitude atan2(x, z) across the width (0 at the image
centre), latitude asin(y / |p|) down the height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

NUMPY = SimpleNamespace(
    sqrt=np.sqrt,
    sin=np.sin,
    cos=np.cos,
    atan2=np.arctan2,
    asin=np.arcsin,
    select=np.where,
    maximum=np.maximum,
    minimum=np.minimum,
    abs=np.abs,
)


def drjit_namespace() -> SimpleNamespace:
    import drjit as dr

    return SimpleNamespace(
        sqrt=dr.sqrt,
        sin=dr.sin,
        cos=dr.cos,
        atan2=dr.atan2,
        asin=dr.asin,
        select=dr.select,
        maximum=dr.maximum,
        minimum=dr.minimum,
        abs=dr.abs,
    )


@dataclass(frozen=True)
class CameraModel:
    """A COLMAP camera: model name, image size and parameters (pixels)."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]
    max_theta: float = math.pi  # fisheye image circle: half the field of view

    def to_json(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "width": self.width,
            "height": self.height,
            "params": [float(p) for p in self.params],
        }


def fisheye_distort(theta: Any, k: tuple[float, ...]) -> Any:
    t2 = theta * theta
    return theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def fisheye_undistort(theta_d: Any, k: tuple[float, ...], iterations: int = 12) -> Any:
    """Invert θd = θ(1 + k1θ² + …) by Newton's method (few iterations: k are small)."""
    theta = theta_d
    for _ in range(iterations):
        t2 = theta * theta
        f = fisheye_distort(theta, k) - theta_d
        df = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
        theta = theta - f / df
    return theta


def unproject(cam: CameraModel, u: Any, v: Any, xp: SimpleNamespace = NUMPY) -> tuple:
    """Pixel coordinates → unit ray direction (x, y, z) in the camera frame, and validity."""
    p = cam.params
    if cam.model == "PINHOLE":
        x, y = (u - p[2]) / p[0], (v - p[3]) / p[1]
        n = xp.sqrt(x * x + y * y + 1)
        return x / n, y / n, 1 / n, (u >= 0) & (u <= cam.width) & (v >= 0) & (v <= cam.height)
    if cam.model == "OPENCV_FISHEYE":
        xd, yd = (u - p[2]) / p[0], (v - p[3]) / p[1]
        theta_d = xp.sqrt(xd * xd + yd * yd)
        theta = fisheye_undistort(theta_d, p[4:8])
        scale = xp.select(theta_d > 1e-12, xp.sin(theta) / xp.maximum(theta_d, 1e-12), 1.0)
        # Past the lens' monotonic range Newton finds no (or a wrong) root: outside the image.
        converged = xp.abs(fisheye_distort(theta, p[4:8]) - theta_d) < 1e-4
        valid = converged & (theta <= cam.max_theta) & (theta >= 0)
        return xd * scale, yd * scale, xp.cos(theta), valid
    if cam.model == "EQUIRECTANGULAR":
        lon = (u / cam.width - 0.5) * (2 * math.pi)
        lat = (v / cam.height - 0.5) * math.pi
        return xp.cos(lat) * xp.sin(lon), xp.sin(lat), xp.cos(lat) * xp.cos(lon), lat == lat
    raise ValueError(f"unsupported camera model {cam.model}")


def project(cam: CameraModel, x: Any, y: Any, z: Any, xp: SimpleNamespace = NUMPY) -> tuple:
    """Camera-frame points → pixel coordinates (u, v)."""
    p = cam.params
    if cam.model == "PINHOLE":
        return p[0] * x / z + p[2], p[1] * y / z + p[3]
    if cam.model == "OPENCV_FISHEYE":
        r = xp.sqrt(x * x + y * y)
        theta = xp.atan2(r, z)
        scale = xp.select(r > 1e-15, fisheye_distort(theta, p[4:8]) / xp.maximum(r, 1e-15), 0.0)
        return p[0] * x * scale + p[2], p[1] * y * scale + p[3]
    if cam.model == "EQUIRECTANGULAR":
        n = xp.sqrt(x * x + y * y + z * z)
        lon, lat = xp.atan2(x, z), xp.asin(y / n)
        return cam.width * (0.5 + lon / (2 * math.pi)), cam.height * (0.5 + lat / math.pi)
    raise ValueError(f"unsupported camera model {cam.model}")


def project_inside(cam: CameraModel, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (K, 2) of camera-frame points (K, 3) and whether each falls inside the image:
    in front of a pinhole, within a fisheye's image circle; anywhere for a 360° camera."""
    x, y, z = np.asarray(pts, np.float64).T
    with np.errstate(invalid="ignore", divide="ignore"):
        u, v = project(cam, x, y, z)
        if cam.model == "EQUIRECTANGULAR":
            return np.stack([u, v], -1), np.isfinite(u) & np.isfinite(v)
        inside = np.isfinite(u) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        if cam.model == "PINHOLE":
            inside &= z > 0
        elif cam.model == "OPENCV_FISHEYE":
            inside &= np.arctan2(np.hypot(x, y), z) <= cam.max_theta
    return np.stack([u, v], -1), inside


def pixel_rays(cam: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays through every pixel centre, (H, W, 3), and their validity (H, W)."""
    v, u = np.meshgrid(np.arange(cam.height) + 0.5, np.arange(cam.width) + 0.5, indexing="ij")
    x, y, z, valid = unproject(cam, u, v)
    return np.stack([x, y, z], -1), np.broadcast_to(valid, u.shape)


def camera_from_spec(camera: Any) -> CameraModel:
    """The true camera of a spec's `probe.camera` (fov → equidistant fisheye / pinhole)."""
    w, h = camera.width, camera.height
    if camera.model == "EQUIRECTANGULAR":
        return CameraModel("EQUIRECTANGULAR", w, h, (float(w), float(h)))
    if camera.params is not None:
        params = tuple(float(p) for p in camera.params)
        return CameraModel(camera.model, w, h, params)
    if camera.model == "PINHOLE":
        f = (w / 2) / math.tan(camera.fov / 2)
        return CameraModel("PINHOLE", w, h, (f, f, w / 2, h / 2))
    # Equidistant fisheye whose image circle of `fov` just fits the shorter side.
    f = (min(w, h) / 2) / (camera.fov / 2)
    return CameraModel(
        "OPENCV_FISHEYE", w, h, (f, f, w / 2, h / 2, 0.0, 0.0, 0.0, 0.0), camera.fov / 2
    )


@dataclass(frozen=True)
class DualFisheye:
    """A 360° camera of two back-to-back fisheyes on the optical axis (z), stitched into an
    equirectangular frame as if every point lay at ``distance`` (m) from the centre; the
    lenses are cross-faded over ``blend`` (rad, full width) around the seam (z = 0)."""

    baseline: float
    distance: float
    blend: float

    def front_weight(self, z: Any, xp: SimpleNamespace = NUMPY) -> Any:
        """How much of unit direction (., ., z) the front lens gives: 1 ahead, 0 behind."""
        half = math.sin(self.blend / 2)
        if half <= 0.0:
            return xp.select(z >= 0, 1.0, 0.0)
        t = xp.minimum(xp.maximum((z + half) / (2 * half), 0.0), 1.0)
        return t * t * (3.0 - 2.0 * t)

    def ray(self, x: Any, y: Any, z: Any, front: Any, xp: SimpleNamespace = NUMPY) -> tuple:
        """The ray the stitched panorama's direction (x, y, z) was really seen along.

        ``front`` says which lens shows it. Returns the lens centre's z (its x and y are
        0) and the unnormalised direction toward the point the stitcher assumed, both in
        the camera frame; points nearer or farther than ``distance`` land off their true
        direction by about baseline/2 · sin(angle to the axis) · (1/range - 1/distance).
        """
        oz = xp.select(front, 0.5 * self.baseline, -0.5 * self.baseline)
        d = self.distance
        return oz, (x * d, y * d, z * d - oz)
