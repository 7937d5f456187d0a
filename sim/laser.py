"""The laser ring projector of a profiling probe (002): its geometry and its lit rays.

The geometry contract is `formats.laser.Laser` (camera frame, OpenCV axes): the apex at
(offset_x, offset_y, baseline), the axis R_y(yaw)·R_x(pitch)·z, every lit ray at α/2
from the axis. Azimuths φ around the axis are measured from e1 (the camera's x axis made
square to the laser axis, image right) toward e2 = axis × e1 (image down), so φ runs
clockwise in the image, like θ on the wall seen along +s.

The light sheet's thickness is a Gaussian in the angle from the axis whose full width at
half maximum makes a stripe of `stripe_width` on the nominal wall. Nothing here imports
Mitsuba: the spec validator uses it, and so do the renderer and the truth stripes.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from formats.laser import Laser as LaserGeometry

from .camera_models import camera_from_spec, project_inside


class LaserScene(Protocol):
    """What these functions read of a scene spec (`sim.spec.Spec`): its probe (laser,
    camera) and its pipe. A protocol rather than the class, because sim.spec's validator
    calls `laser_wall_check`: importing the class here, even for type hints only, made the
    two modules import each other."""

    probe: Any
    pipe: Any


FWHM_PER_SIGMA = 2 * math.sqrt(2 * math.log(2))
STRIPE_AZIMUTHS = 720  # samples of the truth stripe per frame
_CHECK_AZIMUTHS = 72


def laser_geometry(spec: LaserScene, nominal: bool = False) -> LaserGeometry:
    """The laser of a spec as laser.json holds it; `nominal` drops the misalignment."""
    las = spec.probe.laser
    misaligned = not nominal
    return LaserGeometry(
        baseline_m=las.baseline,
        opening_angle_deg=math.degrees(las.opening_angle),
        pitch_deg=math.degrees(las.pitch) if misaligned else 0.0,
        yaw_deg=math.degrees(las.yaw) if misaligned else 0.0,
        offset_m=tuple(las.offset) if misaligned else (0.0, 0.0),
        stripe_width_m=las.stripe_width,
        power_w=las.power,
        colour=tuple(las.colour),
        wavelength_nm=las.wavelength * 1e9,
        extra={"sheet_fwhm_rad": sheet_sigma(spec) * FWHM_PER_SIGMA},
    )


def nominal_wall_radius(spec: LaserScene) -> float:
    """Distance from the axis to the wall the stripe width is specified on: the nominal
    half size where the pipe starts (m)."""
    pipe = spec.pipe
    return (pipe.diameter or min(pipe.width, pipe.height)) / 2


def sheet_sigma(spec: LaserScene) -> float:
    """σ of the sheet's Gaussian in the angle from the laser axis (rad).

    A ray at β from the axis meets a cylinder of radius R at z = R / tan β, so a change
    dβ moves the stripe by R dβ / sin²β along the wall.
    """
    las = spec.probe.laser
    sin_g = math.sin(las.opening_angle / 2)
    return las.stripe_width / FWHM_PER_SIGMA * sin_g**2 / nominal_wall_radius(spec)


def basis(geom: LaserGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(axis, e1, e2): the laser axis and the two directions φ = 0 and φ = 90° square to it."""
    a = geom.axis
    x = np.array([1.0, 0.0, 0.0])
    e1 = x - x.dot(a) * a
    e1 /= np.linalg.norm(e1)
    return a, e1, np.cross(a, e1)


def ray_directions(geom: LaserGeometry, phi: np.ndarray) -> np.ndarray:
    """Unit directions (K, 3) of the lit rays at azimuths phi, in the camera frame."""
    a, e1, e2 = basis(geom)
    g = geom.half_angle
    phi = np.asarray(phi, dtype=np.float64)[:, None]
    return math.cos(g) * a + math.sin(g) * (np.cos(phi) * e1 + np.sin(phi) * e2)


def stripe_azimuths(n: int = STRIPE_AZIMUTHS) -> np.ndarray:
    return 2 * math.pi * np.arange(n) / n


def cylinder_hits(geom: LaserGeometry, phi: np.ndarray, radius: float) -> np.ndarray:
    """Where the lit rays meet a cylinder of `radius` about the optical axis (K, 3); NaN
    where a ray runs parallel to it."""
    o, d = geom.apex, ray_directions(geom, phi)
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - radius**2
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
    t = np.where(a > 1e-12, t, np.nan)
    return o + t[:, None] * d


def _seen(spec: LaserScene, pts: np.ndarray) -> np.ndarray:
    """Whether camera-frame points fall inside the camera's image (on an axial probe)."""
    return project_inside(camera_from_spec(spec.probe.camera), pts)[1]


def laser_wall_check(spec: LaserScene) -> str | None:
    """Why the laser cannot light the wall where the camera sees it, or None.

    Checked on the nominal cylinder (the pipe's smallest and largest half size) with the
    probe on the axis: every azimuth of the ring must meet it inside the image.
    """
    las = spec.probe.laser
    o = spec.pipe.ovality / 2
    radii = {spec.pipe.min_half_size(), spec.pipe.max_size() / 2 * (1 + o)}
    if math.hypot(*las.offset) >= min(radii):
        return "probe.laser.offset: the laser apex lies outside the pipe"
    phi = stripe_azimuths(_CHECK_AZIMUTHS)
    for nominal, field in ((True, "opening_angle"), (False, "pitch")):
        geom = laser_geometry(spec, nominal)
        for r in sorted(radii):
            pts = cylinder_hits(geom, phi, r)
            seen = _seen(spec, pts)
            if seen.all():
                continue
            k = int(np.flatnonzero(~seen)[0])
            p = pts[k]
            where = (
                "nowhere (a ray parallel to the wall)"
                if not np.isfinite(p).all()
                else f"{math.degrees(math.atan2(math.hypot(p[0], p[1]), p[2])):.0f} deg from "
                f"the optical axis, {p[2] * 1e3:.3g} mm ahead of the lens"
            )
            what = "the light cone" if nominal else "the misaligned light cone (pitch, yaw, offset)"
            return (
                f"probe.laser.{field}: {what} (opening angle {geom.opening_angle_deg:g} deg, "
                f"baseline {geom.baseline_m * 1e3:g} mm) meets the wall outside the camera's "
                f"view at {int((~seen).sum())} of {len(phi)} azimuths (e.g. {where})"
            )
    return None
