"""The laser ring projector of a profiling probe (002): laser.json and the truth stripes.

A laser projector emits a cone of light from its apex; α is the cone's full opening
angle (α = 180° is a light plane square to its axis, 002's arrangement). Its geometry is
given in the camera frame (OpenCV: x right, y down, z forward) by a baseline along the
optical axis and a mounting misalignment:

    apex = (offset_x, offset_y, baseline)
    axis = R_y(yaw) · R_x(pitch) · (0, 0, 1)

A lit ray leaves the apex at α/2 from the axis. `observed/laser.json` holds the nominal
values (a datasheet: no misalignment); `truth/laser.json` the ones the renderer used.
`truth/stripes/NNNNNN.npz` holds, per frame, the lit curve sampled at azimuths `phi`
around the laser axis (φ = 0 toward the camera's +x, image right; φ = 90° toward +y,
image down): `points` (K, 3) on the wall in world metres, `pixels` (K, 2) their
projection (COLMAP pixel convention: (0, 0) is the top-left corner of the image), and
`visible` (K,) whether the camera sees the point (in the image and not occluded).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .files import atomic_path, read_json_object, write_json

STRIPE_KEYS = ("phi", "points", "pixels", "visible")


@dataclass(frozen=True)
class Laser:
    """A laser cone in the camera frame; lengths in metres, angles in degrees."""

    baseline_m: float  # apex ahead of the camera centre along the optical axis
    opening_angle_deg: float = 180.0
    pitch_deg: float = 0.0  # rotation of the axis about the camera x axis
    yaw_deg: float = 0.0  # then about the camera y axis
    offset_m: tuple[float, float] = (0.0, 0.0)  # apex off the optical axis (x, y)
    stripe_width_m: float = 0.0003  # full width at half maximum of the stripe on the wall
    power_w: float = 0.005
    colour: tuple[float, float, float] = (1.0, 0.0, 0.0)
    wavelength_nm: float = 650.0
    extra: dict[str, Any] = field(default_factory=dict)  # anything else the file carries

    @property
    def apex(self) -> np.ndarray:
        return np.array([self.offset_m[0], self.offset_m[1], self.baseline_m])

    @property
    def axis(self) -> np.ndarray:
        p, y = math.radians(self.pitch_deg), math.radians(self.yaw_deg)
        # R_x(p) · z = (0, -sin p, cos p); then R_y(y).
        v = np.array([0.0, -math.sin(p), math.cos(p)])
        return np.array(
            [
                v[0] * math.cos(y) + v[2] * math.sin(y),
                v[1],
                -v[0] * math.sin(y) + v[2] * math.cos(y),
            ]
        )

    @property
    def half_angle(self) -> float:
        """α/2 in radians: the angle between every lit ray and the axis."""
        return math.radians(self.opening_angle_deg) / 2


_NUMBERS = (
    "baseline_m",
    "opening_angle_deg",
    "pitch_deg",
    "yaw_deg",
    "stripe_width_m",
    "power_w",
    "wavelength_nm",
)
_PAIRS = {"offset_m": 2, "colour": 3}


def laser_dict(laser: Laser) -> dict[str, Any]:
    data = {k: v for k, v in asdict(laser).items() if k != "extra"}
    data = {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}
    return {**laser.extra, **data}


def write_laser(path: Path, laser: Laser) -> None:
    write_json(path, laser_dict(laser))


def parse_laser(data: dict[str, Any], source: str) -> Laser:
    """A Laser from laser.json's fields; a wrong or missing field is one line naming it."""
    known = {f.name for f in fields(Laser)} - {"extra"}
    values: dict[str, Any] = {}
    if "baseline_m" not in data:
        raise InputError(f"{source}: field 'baseline_m' missing (expected metres, > 0)")
    for name in _NUMBERS:
        if name in data:
            v = data[name]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise InputError(f"{source}: field '{name}' must be a finite number, got {v!r}")
            values[name] = float(v)
    for name, n in _PAIRS.items():
        if name in data:
            v = data[name]
            if (
                not isinstance(v, list)
                or len(v) != n
                or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
            ):
                raise InputError(f"{source}: field '{name}' must be a list of {n} numbers")
            values[name] = tuple(float(x) for x in v)
    if values["baseline_m"] <= 0:
        raise InputError(
            f"{source}: field 'baseline_m' must be > 0 m (the laser ahead of the lens)"
        )
    alpha = values.get("opening_angle_deg", 180.0)
    if not 0 < alpha < 360:
        raise InputError(
            f"{source}: field 'opening_angle_deg' must be in (0, 360) deg, got {alpha}"
        )
    extra = {k: v for k, v in data.items() if k not in known}
    return Laser(**values, extra=extra)


def read_laser(path: Path) -> Laser:
    path = Path(path)
    return parse_laser(read_json_object(path, "a laser geometry (baseline_m, …)"), str(path))


def write_stripe(
    path: Path, phi: np.ndarray, points: np.ndarray, pixels: np.ndarray, visible: np.ndarray
) -> None:
    with atomic_path(Path(path), keep_name=True) as tmp:
        np.savez_compressed(
            tmp,
            phi=np.asarray(phi, float),
            points=np.asarray(points, float),
            pixels=np.asarray(pixels, float),
            visible=np.asarray(visible, bool),
        )


def read_stripe(path: Path) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: missing (expected a truth stripe {STRIPE_KEYS})")
    try:
        with np.load(path) as data:
            out = {k: data[k] for k in STRIPE_KEYS}
    except (KeyError, ValueError, OSError) as exc:
        raise InputError(f"{path}: not a stripe file with {STRIPE_KEYS} ({exc})") from None
    return out


@dataclass(frozen=True)
class CalibrationTarget:
    """A laser calibration clip's reference pipe (`observed/calibration/laser/target.json`):
    a straight round pipe of known diameter, the camera on its axis looking along it at a
    known stage position per clip frame (docs/simulator.md)."""

    diameter_m: float
    positions_m: np.ndarray  # camera centre along the pipe axis, per clip frame
    features: list[dict[str, Any]]

    def pipe_from_cam(self, frame: int) -> np.ndarray:
        """The pose of the camera in the pipe's frame (axis z through the origin)."""
        pose = np.eye(4)
        pose[2, 3] = self.positions_m[frame]
        return pose


def read_calibration_target(path: Path) -> CalibrationTarget:
    path = Path(path)
    data = read_json_object(path, "a laser calibration target (pipe, stages)")
    pipe = data.get("pipe")
    if not isinstance(pipe, dict) or pipe.get("section", "round") != "round":
        raise InputError(f"{path}: field 'pipe' must describe a round reference pipe")
    d = pipe.get("diameter_m")
    if isinstance(d, bool) or not isinstance(d, int | float) or not d > 0:
        raise InputError(f"{path}: field 'pipe.diameter_m' must be a number > 0 (metres)")
    stages = data.get("stages")
    positions = stages.get("positions_m") if isinstance(stages, dict) else None
    if (
        not isinstance(positions, list)
        or not positions
        or not all(isinstance(p, int | float) and not isinstance(p, bool) for p in positions)
    ):
        raise InputError(
            f"{path}: field 'stages.positions_m' must be a non-empty list of numbers (metres)"
        )
    features = data.get("features", [])
    if not isinstance(features, list):
        raise InputError(f"{path}: field 'features' must be a list")
    return CalibrationTarget(float(d), np.asarray(positions, float), features)
