"""Stage: video stabilisation as 003 ran it (VidStab), with OpenCV's feature tracking.

VidStab's recipe, written here with OpenCV: corners (`cv2.goodFeaturesToTrack`) of each
frame tracked into the next (`cv2.calcOpticalFlowPyrLK`), a similarity fitted to the
tracks with RANSAC (`cv2.estimateAffinePartial2D`: shift, turn, zoom), the camera's path
in the image accumulated from them, smoothed by a moving average of `radius` frames each
side, and every frame warped by the difference between the smoothed and the actual path,
zoomed by `zoom` so less of the black border shows.

A warp moves pixels, not the camera: for SfM the stabilised frames are no longer images
of the camera in camera.json. The stage therefore writes each frame's warp
(`stabilisation.json`: 3 × 3, original OpenCV pixel → stabilised OpenCV pixel; OpenCV
puts the top-left pixel's centre at (0, 0)), and `classic_sfm` either maps its keypoints
back through it (`stabilised_warps = "undo"`, the model belongs to the original frames)
or takes the warped frames as they are (`"ignore"`, what 003 did with VidStab's output).

With `enabled = false` (the `off` preset) the frames are passed on as they are (hard
links) with identity warps.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import cv2
import numpy as np
from pydantic import Field

from formats.errors import InputError
from formats.files import write_json
from formats.layout import RUN
from formats.names import frame_names

from .colmap_model import link_frames
from .stabilisation import frame_motion, stabilising_warps
from .stage import Produced, StageConf

log = logging.getLogger(__name__)

NAME = "stabilise"
INPUTS = {"frames": Produced(RUN.frames), "mask": Produced(RUN.frames_mask, optional=True)}
OUTPUTS = (RUN.stabilised, RUN.stabilisation)


class Conf(StageConf):
    """enabled: warp the frames (else pass them on); radius: frames each side of the
    moving average that smooths the path; zoom: the warp's enlargement about the image
    centre (hides the border); corners, quality: goodFeaturesToTrack's count and
    quality level."""

    enabled: bool = False
    radius: int = Field(15, ge=1)
    zoom: float = Field(1.04, ge=1.0, le=2.0)
    corners: int = Field(400, ge=8)
    quality: float = Field(0.01, gt=0, lt=1)


confs = {"off": Conf(), "vidstab": Conf(enabled=True)}


# --------------------------------------------------------------------------- stage


def _read_grey(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputError(f"{path}: not an image OpenCV can read")
    return image


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    frames = Path(inputs["frames"])
    names = frame_names(frames)
    target = out_dir / RUN.stabilised
    if target.exists():
        shutil.rmtree(target)
    if not conf.enabled:
        link_frames(frames, target)
        identity = np.eye(3).tolist()
        write_json(
            out_dir / RUN.stabilisation,
            {"enabled": False, "warps": {n: identity for n in names}},
        )
        return target
    mask = None
    if inputs.get("mask") is not None:
        mask = (_read_grey(Path(inputs["mask"])) > 0).astype(np.uint8) * 255
    motions, support = [], []
    prev = _read_grey(frames / names[0]) if names else None
    for name in names[1:]:
        grey = _read_grey(frames / name)
        motion, tracks = frame_motion(prev, grey, mask, conf.corners, conf.quality)
        motions.append(motion)
        support.append(tracks)
        prev = grey
    h, w = prev.shape if prev is not None else (0, 0)
    warps = stabilising_warps(np.array(motions).reshape(-1, 4), conf.radius, (w, h), conf.zoom)
    target.mkdir(parents=True)
    for name, warp in zip(names, warps, strict=True):
        image = cv2.imread(str(frames / name), cv2.IMREAD_COLOR)
        out = cv2.warpAffine(image, warp[:2], (w, h), flags=cv2.INTER_LINEAR)
        cv2.imwrite(str(target / name), out)
    shifts = [float(np.hypot(*(warp[:2, 2] - warps[0][:2, 2]))) for warp in warps]
    log.info(
        "stabilise: %d frames, corrections up to %.1f px, %d frame pairs without motion",
        len(names),
        max(shifts, default=0.0),
        sum(1 for s in support if s == 0),
    )
    write_json(
        out_dir / RUN.stabilisation,
        {
            "enabled": True,
            "radius": conf.radius,
            "zoom": conf.zoom,
            "convention": "original OpenCV pixel -> stabilised OpenCV pixel (3x3)",
            "warps": {n: warp.tolist() for n, warp in zip(names, warps, strict=True)},
            "motion": [m.tolist() for m in motions],
            "tracks": support,
        },
    )
    return target
