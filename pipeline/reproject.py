"""Stage: equirectangular panoramas → nine perspective views each (000, 2.2 and Table 1).

The panoramic sphere is covered by a cube: six 90° perspective faces. The face that
shows the camera platform (or rope, or robot) repeats in every frame and would be
matched with itself, so it is dropped; four more horizontal views turned 45° about the
vertical add overlap between neighbours, and the down view is widened to 120° so that it
overlaps every other view. Nine views per panorama, a rigid rig: `views.json` holds each
view's PINHOLE camera and its rotation from the panorama camera, for rig SfM.

Directions are in the panorama camera's frame as COLMAP's EQUIRECTANGULAR model has it
(x right, y down, z at the image centre); the remap tables are computed once, through
pycolmap's projection, and applied with cv2.remap, wrapping at the seam.
"""

from __future__ import annotations

import logging
import math
import shutil
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pycolmap
from pydantic import Field

from formats.errors import InputError
from formats.files import write_json
from formats.images import read_png, write_png
from formats.layout import DATASET, RUN
from formats.names import frame_names
from formats.observed import read_camera, read_inspection

from .equirect import equirect_to_views, pinhole, remap_tables, view_maps
from .stage import Observed, Produced, StageConf

log = logging.getLogger(__name__)

NAME = "reproject"
INPUTS = {
    "frames": Produced(RUN.frames),
    "camera": Produced(RUN.camera),
    "inspection": Observed(DATASET.inspection),
}
OUTPUTS = ("views.json", "views")
# Each view: forward direction and image-down direction in the panorama camera's frame.
CUBE = {
    "front": ((0, 0, 1), (0, 1, 0)),
    "right": ((1, 0, 0), (0, 1, 0)),
    "back": ((0, 0, -1), (0, 1, 0)),
    "left": ((-1, 0, 0), (0, 1, 0)),
    "up": ((0, -1, 0), (0, 0, 1)),
    "down": ((0, 1, 0), (0, 0, -1)),
}
_S = math.sqrt(0.5)
TURNED = {  # the cube turned 45° about the vertical: four more horizontal views
    "front-right": ((_S, 0, _S), (0, 1, 0)),
    "back-right": ((_S, 0, -_S), (0, 1, 0)),
    "back-left": ((-_S, 0, -_S), (0, 1, 0)),
    "front-left": ((-_S, 0, _S), (0, 1, 0)),
}
Face = Literal["front", "right", "back", "left", "up", "down"]


class Conf(StageConf):
    """size: view width = height in pixels ("auto": the panorama's own pixel density, a
    quarter of its width); fov_deg: the views' field of view; drop: the face that shows
    the platform; widen: the face widened to widen_deg. "auto" takes both from
    inspection.json: a shaft camera hangs from a rope (drop up, widen down the shaft); an
    axial camera on a pole has it behind (drop back), on a crawler below (drop down), and
    looks along the pipe (widen front). only: one perspective instead of nine (the
    paper's CCTV-like baselines), looking at the wall ("side") or along the pipe
    ("front"). layout: 000's cube ("cube": nine views as above), pycolmap.panorama's
    twelve views at pitches −35°, 0° and 35° ("pitched", preset `pitched-12`), or "auto"
    (preset `by-camera`, the method's): pitched for a one-lens 360° camera, the cube for a
    stitched two-lens one (inspection.json's probe.camera_lenses), whose seam and
    parallax the tilted views look across (docs/panoramic.md)."""

    size: Literal["auto"] | int = "auto"
    fov_deg: float = Field(90.0, gt=0, lt=180)
    drop: Literal["auto"] | Face | None = "auto"
    widen: Literal["auto"] | Face | None = "auto"
    widen_deg: float = Field(120.0, gt=0, lt=180)
    only: Literal["side", "front"] | None = None
    layout: Literal["auto", "cube", "pitched"] = "cube"


confs = {
    "paper": Conf(),
    "by-camera": Conf(layout="auto"),
    "side-view": Conf(only="side"),
    "front-view": Conf(only="front"),
    "pitched-12": Conf(layout="pitched"),
}


def platform_faces(mount: str, platform: str) -> tuple[str, str]:
    """(dropped face, widened face) for a camera mount and what carries the camera."""
    if mount == "transverse":
        return ("down" if platform == "crawler" else "up"), "down"
    return ("down" if platform == "crawler" else "back"), "front"


def along_pipe_face(mount: str) -> str:
    """The face that looks along the pipe: down a shaft, ahead in a pipe."""
    return "down" if mount == "transverse" else "front"


def side_face(mount: str) -> str:
    """A face that looks at the wall across the pipe."""
    return "front" if mount == "transverse" else "right"


def layout_for(conf: Conf, lenses: int) -> str:
    """The layout of a conf for a camera of `lenses` lenses: "auto" takes the pitched
    twelve for one lens, the cube for a stitched camera."""
    if conf.layout != "auto":
        return conf.layout
    return "pitched" if lenses == 1 else "cube"


def resolve_scheme(conf: Conf, mount: str, platform: str, lenses: int = 1) -> dict[str, Any]:
    """The conf with "auto" and "only" turned into explicit faces and a layout for this
    probe."""
    out = conf.model_dump()
    out["layout"] = layout_for(conf, lenses)
    if conf.only is not None:
        face = along_pipe_face(mount) if conf.only == "front" else side_face(mount)
        out.update(views=[face], drop=None, widen=None)
        return out
    if out["layout"] == "pitched":  # pycolmap.panorama's layout drops and widens nothing
        out.update(drop=None, widen=None)
        return out
    drop, widen = platform_faces(mount, platform)
    if conf.drop == "auto":
        out["drop"] = drop
    if conf.widen == "auto":
        out["widen"] = widen
    return out


def view_rotation(forward, down) -> np.ndarray:
    """view_from_cam rotation: rows are the view's x (right), y (down), z (forward)."""
    z = np.asarray(forward, float) / np.linalg.norm(forward)
    y = np.asarray(down, float) - np.dot(down, z) * z
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z])


def nine_views(conf: dict[str, Any]) -> dict[str, tuple[np.ndarray, float]]:
    """name → (view_from_cam rotation, field of view in degrees) of a resolved scheme
    (see resolve_scheme): the nine views, the one view of a baseline, or the twelve of
    the pitched layout."""
    faces = {**CUBE, **TURNED}
    for key in ("drop", "widen"):
        if conf.get(key) is not None and conf[key] not in CUBE:
            raise InputError(f"reproject: {key} {conf[key]!r} is not one of {sorted(CUBE)}")
    if conf.get("layout") == "pitched" and not conf.get("views"):
        return pitched_views(conf["fov_deg"])
    names = conf.get("views") or [n for n in faces if n != conf["drop"]]
    out = {}
    for name in names:
        fov = conf["widen_deg"] if name == conf.get("widen") else conf["fov_deg"]
        out[name] = (view_rotation(*faces[name]), fov)
    return out


PITCHES_DEG = (-35.0, 0.0, 35.0)


def pitched_views(fov_deg: float) -> dict[str, tuple[np.ndarray, float]]:
    """pycolmap.panorama's overlapping layout: four views 90° apart at each pitch of
    PITCHES_DEG (up is negative y), the upper row turned 45°; nothing dropped or widened.
    For a camera lowered down a shaft the tilted rows look up and down it, where the wall
    stays in view for more panoramas."""
    out = {}
    for pitch in PITCHES_DEG:
        turn = 45.0 if pitch > 0 else 0.0
        for k in range(4):
            yaw, p = math.radians(90 * k + turn), math.radians(pitch)
            forward = (math.cos(p) * math.sin(yaw), -math.sin(p), math.cos(p) * math.cos(yaw))
            row = "level" if pitch == 0 else f"{'up' if pitch > 0 else 'down'}{abs(pitch):.0f}"
            out[f"{row}-yaw{90 * k + turn:.0f}"] = (
                view_rotation(forward, (0, 1, 0)),
                fov_deg,
            )
    return out


def view_size(conf: Conf, pano: pycolmap.Camera) -> int:
    """Views at the panorama's pixel density: a 90° view spans a quarter of its width."""
    return pano.width // 4 if conf.size == "auto" else int(conf.size)


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    """Views of every extracted panorama into out_dir/views/<view>/<frame>.png, and
    views.json (each view's camera and cam_from_rig rotation; the rig is the panorama
    camera)."""
    out_dir = Path(out_dir)
    views_json = out_dir / "views.json"
    pano = read_camera(inputs["camera"])
    if pano.model.name != "EQUIRECTANGULAR" or pano.width != 2 * pano.height:
        raise InputError(
            f"{inputs['camera']}: field 'model' must be a 2:1 EQUIRECTANGULAR camera, got "
            f"{pano.model.name} {pano.width}x{pano.height}"
        )
    inspection = read_inspection(inputs["inspection"])
    resolved = resolve_scheme(conf, inspection.mount, inspection.platform, inspection.camera_lenses)
    scheme = nine_views(resolved)
    size = view_size(conf, pano)
    cams = {name: pinhole(size, fov) for name, (_, fov) in scheme.items()}
    maps = remap_tables({n: view_maps(pano, cams[n], rot) for n, (rot, _) in scheme.items()})
    names = frame_names(inputs["frames"])
    shutil.rmtree(out_dir / "views", ignore_errors=True)  # an earlier run's other scheme
    for frame in names:
        for view, image in equirect_to_views(read_png(inputs["frames"] / frame), maps).items():
            write_png(out_dir / "views" / view / frame, image)
    write_json(
        views_json,
        {
            "views": {
                name: {
                    "camera": {
                        "model": "PINHOLE",
                        "width": c.width,
                        "height": c.height,
                        "params": list(map(float, c.params)),
                    },
                    "cam_from_rig_rotation": scheme[name][0].tolist(),
                }
                for name, c in cams.items()
            },
            "frames": names,
            "scheme": resolved,
        },
    )
    log.info("reproject: %d panoramas into %d views each", len(names), len(scheme))
    return views_json
