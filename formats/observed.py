"""What a real inspection gives: the video, the nominal camera and what the inspector knows.

A dataset's `observed/` folder, or any folder holding the same files from a real probe,
is the only input of a pipeline. camera.json is a COLMAP camera model ({model, width,
height, params}, pycolmap is the reference); inspection.json holds the nominal section
and size, the frame rate and the probe.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import InputError
from .files import read_json_object, write_json
from .layout import DATASET

CAMERA_MODELS = {"PINHOLE", "OPENCV_FISHEYE", "EQUIRECTANGULAR", "OPENCV", "SIMPLE_RADIAL"}
IDENTITY_FILES = (DATASET.camera, DATASET.inspection, DATASET.video)


@dataclass(frozen=True)
class Inspection:
    """Nominal pipe shape and size, and the recording."""

    section: str  # "round" | "box"
    diameter: float | None
    width: float | None
    height: float | None
    frame_rate: float
    raw: dict[str, Any]

    @property
    def size(self) -> float:
        """The characteristic size: diameter, or the larger box side (m)."""
        return self.diameter if self.section == "round" else max(self.width, self.height)

    @property
    def aspect(self) -> float:
        """A box's smaller side over its larger (1 for a round pipe or a square box)."""
        if self.section == "round":
            return 1.0
        return min(self.width, self.height) / max(self.width, self.height)

    @property
    def perimeter(self) -> float:
        if self.section == "round":
            return math.pi * self.diameter
        return 2 * (self.width + self.height)

    @property
    def changes_size(self) -> bool:
        """Whether the pipe changes size along the way (a reducer)."""
        return bool(self.raw.get("reduces_to"))

    @property
    def mount(self) -> str:
        return self.raw.get("mount", "axial")

    @property
    def platform(self) -> str:
        return self.raw.get("probe", {}).get("platform", "none")

    @property
    def camera_lenses(self) -> int:
        """The camera's lens count from its datasheet: 2 for a 360° camera of two
        back-to-back fisheyes stitched into one frame; 1 where not given."""
        return int(self.raw.get("probe", {}).get("camera_lenses", 1))


def observed_dir(path: Path) -> Path:
    """`path/observed` for a dataset, or `path` itself when it holds the observed files."""
    path = Path(path)
    if (path / DATASET.observed).is_dir():
        return path / DATASET.observed
    if (path / DATASET.video).exists() or (path / DATASET.camera).exists():
        return path
    raise InputError(f"{path}: neither a dataset (no observed/) nor a folder with video.mp4")


def observed_hash(observed: Path) -> str:
    """Identity of the observed input: a run belongs to these exact files."""
    h = hashlib.sha256()
    for name in IDENTITY_FILES:
        path = Path(observed) / name
        if path.is_file():
            with open(path, "rb") as f:
                for block in iter(lambda f=f: f.read(1 << 20), b""):
                    h.update(block)
    return h.hexdigest()[:16]


def camera_from_json(data: dict[str, Any], source: str):
    """A COLMAP camera dict → pycolmap.Camera, or InputError saying what is wrong."""
    import pycolmap

    missing = [k for k in ("model", "width", "height", "params") if k not in data]
    if missing:
        raise InputError(f"{source}: missing field(s) {', '.join(missing)} of a COLMAP camera")
    if data["model"] not in CAMERA_MODELS:
        raise InputError(f"{source}: model {data['model']!r} is not one of {sorted(CAMERA_MODELS)}")
    try:
        cam = pycolmap.Camera(
            model=data["model"],
            width=int(data["width"]),
            height=int(data["height"]),
            params=[float(p) for p in data["params"]],
            camera_id=1,
        )
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: pycolmap rejects this camera: {exc}") from None
    bad = [i for i, p in enumerate(cam.params) if not math.isfinite(p)]
    if bad:
        raise InputError(
            f"{source}: field 'params' must be finite numbers, got params[{bad[0]}] = "
            f"{cam.params[bad[0]]}"
        )
    if not cam.verify_params() or cam.width <= 0 or cam.height <= 0:
        n = len(pycolmap.Camera(model=data["model"], width=1, height=1).params_info.split(","))
        raise InputError(
            f"{source}: pycolmap rejects this camera: {data['model']} takes {n} params, "
            f"got {len(data['params'])}, and a positive width and height"
        )
    return cam


def read_camera(path: Path):
    """camera.json → pycolmap.Camera, or one line saying what is wrong with it."""
    data = read_json_object(path, "a COLMAP camera {model, width, height, params}")
    return camera_from_json(data, str(path))


def write_camera(path: Path, data: dict[str, Any]) -> None:
    camera_from_json(data, str(path))  # what is written must read back
    write_json(path, data)


def inspection_from_json(data: dict[str, Any], source: str) -> Inspection:
    section = data.get("section")
    if section not in ("round", "box"):
        raise InputError(f"{source}: field 'section' must be 'round' or 'box', got {section!r}")
    keys = ("diameter_m",) if section == "round" else ("width_m", "height_m")
    for k in keys + ("frame_rate_hz",):
        value = data.get(k)
        if (
            not isinstance(value, int | float)
            or isinstance(value, bool)
            or not math.isfinite(value)
            or value <= 0
        ):
            raise InputError(
                f"{source}: field {k!r} must be a positive finite number, got {value!r}"
            )
    probe = data.get("probe")
    lenses = probe.get("camera_lenses", 1) if isinstance(probe, dict) else 1
    if isinstance(lenses, bool) or lenses not in (1, 2):
        raise InputError(f"{source}: field 'probe.camera_lenses' must be 1 or 2, got {lenses!r}")
    return Inspection(
        section=section,
        diameter=data.get("diameter_m"),
        width=data.get("width_m"),
        height=data.get("height_m"),
        frame_rate=float(data["frame_rate_hz"]),
        raw=data,
    )


def read_inspection(path: Path) -> Inspection:
    data = read_json_object(path, "inspection info {section, diameter_m or width_m/height_m, ...}")
    return inspection_from_json(data, str(path))


def write_inspection(path: Path, data: dict[str, Any]) -> None:
    inspection_from_json(data, str(path))
    write_json(path, data)
