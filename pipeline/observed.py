"""What a real inspection gives: video, calibration and what the inspector knows.

A dataset's `observed/` folder, or any folder holding the same three files from a real
probe, is the only input of a pipeline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pycolmap

from .fileio import InputError, read_json

CAMERA_MODELS = {"PINHOLE", "OPENCV_FISHEYE", "EQUIRECTANGULAR", "OPENCV", "SIMPLE_RADIAL"}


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
    def perimeter(self) -> float:
        if self.section == "round":
            return math.pi * self.diameter
        return 2 * (self.width + self.height)


def observed_dir(path: Path) -> Path:
    """`path/observed` for a dataset, or `path` itself when it holds the observed files."""
    path = Path(path)
    if (path / "observed").is_dir():
        return path / "observed"
    if (path / "video.mp4").exists() or (path / "camera.json").exists():
        return path
    raise InputError(f"{path}: neither a dataset (no observed/) nor a folder with video.mp4")


def load_camera(path: Path) -> pycolmap.Camera:
    """camera.json → pycolmap.Camera, or one line saying what is wrong with it."""
    data = read_json(path, "a COLMAP camera {model, width, height, params}")
    missing = [k for k in ("model", "width", "height", "params") if k not in data]
    if missing:
        raise InputError(f"{path}: missing field(s) {', '.join(missing)} of a COLMAP camera")
    if data["model"] not in CAMERA_MODELS:
        raise InputError(f"{path}: model {data['model']!r} is not one of {sorted(CAMERA_MODELS)}")
    try:
        cam = pycolmap.Camera(
            model=data["model"],
            width=int(data["width"]),
            height=int(data["height"]),
            params=[float(p) for p in data["params"]],
            camera_id=1,
        )
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: pycolmap rejects this camera: {exc}") from None
    if not cam.verify_params() or cam.width <= 0 or cam.height <= 0:
        n = len(pycolmap.Camera(model=data["model"], width=1, height=1).params_info.split(","))
        raise InputError(
            f"{path}: pycolmap rejects this camera: {data['model']} takes {n} params, "
            f"got {len(data['params'])}, and a positive width and height"
        )
    return cam


def load_inspection(path: Path) -> Inspection:
    data = read_json(path, "inspection info {section, diameter_m or width_m/height_m, ...}")
    section = data.get("section")
    if section not in ("round", "box"):
        raise InputError(f"{path}: field 'section' must be 'round' or 'box', got {section!r}")
    keys = ("diameter_m",) if section == "round" else ("width_m", "height_m")
    for k in keys + ("frame_rate_hz",):
        value = data.get(k)
        if not isinstance(value, int | float) or isinstance(value, bool) or value <= 0:
            raise InputError(f"{path}: field {k!r} must be a positive number, got {value!r}")
    return Inspection(
        section=section,
        diameter=data.get("diameter_m"),
        width=data.get("width_m"),
        height=data.get("height_m"),
        frame_rate=float(data["frame_rate_hz"]),
        raw=data,
    )


def video_path(observed: Path) -> Path:
    """The inspection video, checked to open and decode its first frame."""
    import av

    path = Path(observed) / "video.mp4"
    if not path.is_file():
        raise InputError(f"{path}: missing (expected the inspection video)")
    try:
        with av.open(str(path)) as container:
            next(container.decode(video=0))
    except (av.error.FFmpegError, StopIteration, IndexError, OSError) as exc:
        raise InputError(f"{path}: not a readable video ({type(exc).__name__})") from None
    return path
