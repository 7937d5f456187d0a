"""Stage: DIBR unwrapping of every registered frame onto the fitted pipe (001, section 4).

Each pixel of a blank (s, θ) strip is a point on the fitted wall; it is projected into
the frame with the camera model and pose, and takes the colour found there. The strip
runs from the camera's own cross-section to `ahead` in front of it (100 mm in 001 at
15-20 mm bore: six diameters by default). Each strip pixel also gets the blending
weight of the frame pixel it came from: 1 at the image centre, falling linearly to 0 at
the edge of the unwrapped image: along the strip, 1 in the middle of its s range and 0 at
the camera's cross-section and at its far end (001, Fig. 7; `weight` "strip"), or — the
alternative reading, `weight` "image" — by the frame pixel's distance from the principal
point. Pixels the frame does not see weigh 0. Strips are RGBA PNGs, the weight in their
alpha channel, as 001 stores it in the transparency layer.
"""

from __future__ import annotations

import logging
import math
import shutil
from functools import lru_cache
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pycolmap
from pydantic import Field

from formats.files import read_json_object, write_json
from formats.images import read_png, write_png
from formats.layout import RUN
from formats.threads import ordered_map

from .colmap_model import read_model, registered_images
from .pipe_model import PipeModel
from .stage import Produced, StageConf

log = logging.getLogger(__name__)

NAME = "unwrap"
INPUTS = {
    "images": Produced(f"{RUN.sfm}/images"),
    "mask": Produced(RUN.frames_mask, optional=True),
    "sparse": Produced(RUN.sparse),
    "fit": Produced(RUN.fit),
}
OUTPUTS = ("unwrap", "unwrap.json")


class Conf(StageConf):
    """ahead_sizes / near_sizes: where a strip ends and starts, in pipe sizes from the
    camera's cross-section; px_per_mm of the strips and panorama; grid_step: the
    projection is computed every grid_step pixels and interpolated (it is smooth);
    weight / weight_peak: see the module doc."""

    ahead_sizes: float = Field(6.0, gt=0)
    near_sizes: float = 0.0
    px_per_mm: float = Field(10.0, gt=0)
    grid_step: int = Field(4, ge=1)
    weight: Literal["strip", "image"] = "strip"
    weight_peak: float = Field(0.5, gt=0, lt=1)


confs = {"paper": Conf()}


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
) -> tuple[np.ndarray, np.ndarray]:
    """Frame coordinates (map_x, map_y) of every strip pixel; NaN where not visible."""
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
    coarse_x = uv[:, 0].reshape(shape).astype(np.float32)
    coarse_y = uv[:, 1].reshape(shape).astype(np.float32)
    gx, gy = _fine_grid(i1 - i0, width_px, step)
    fine = [cv2.remap(c, gx, gy, cv2.INTER_LINEAR) for c in (coarse_x, coarse_y)]
    return fine[0], fine[1]


@lru_cache(maxsize=8)
def _fine_grid(rows: int, cols: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Coarse-grid coordinates of every strip pixel (cached: strips share their shape)."""
    gx, gy = np.meshgrid(
        np.arange(cols, dtype=np.float32) / step, np.arange(rows, dtype=np.float32) / step
    )
    return gx, gy


def with_weight(image: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """The frame as RGBA, its blending weight (0..1) in the alpha channel."""
    return np.dstack([image[..., :3], np.round(weight * 255).astype(np.uint8)])


def unwrap_frame(rgba: np.ndarray, map_x: np.ndarray, map_y: np.ndarray) -> np.ndarray:
    """The RGBA frame resampled onto the strip (RGBA uint8, the weight in alpha).

    Strip pixels the frame does not see (NaN in the maps, or outside the image) come out
    transparent: zero weight.
    """
    # COLMAP puts pixel centres at +0.5, OpenCV at integers.
    return cv2.remap(
        rgba,
        map_x - 0.5,
        map_y - 0.5,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    strips_dir = out_dir / "unwrap"
    fit = read_json_object(inputs["fit"], "a fit.json written by the fit stage")
    model = PipeModel.from_json(fit["centreline"])
    rec = read_model(inputs["sparse"])
    camera = next(iter(rec.cameras.values()))
    mask = read_png(inputs["mask"]) if inputs["mask"] is not None else None
    weight = image_weight(camera, mask, radial=conf.weight == "image")
    px = conf.px_per_mm * 1e3
    size = 2 * model.radius if model.section == "round" else max(model.width, model.height)
    width_px = int(round(model.perimeter * px))
    shutil.rmtree(strips_dir, ignore_errors=True)
    strips_dir.mkdir(parents=True)

    def unwrap_one(im) -> dict | None:
        s_cam = float(model.project(im.projection_center()[None])[0])
        rows = strip_rows(s_cam, conf.near_sizes * size, conf.ahead_sizes * size, px)
        rows = (max(rows[0], 0), min(rows[1], int(model.length * px)))
        if rows[1] <= rows[0]:
            return None
        image = read_png(inputs["images"] / im.name)[..., :3]
        cfw = im.cam_from_world().matrix()
        mx, my = unwrap_maps(model, camera, cfw, rows, width_px, px, conf.grid_step)
        strip = unwrap_frame(with_weight(image, weight), mx, my)
        if conf.weight == "strip":
            tent = np.round(strip_weight(len(strip), conf.weight_peak) * 255).astype(np.uint16)
            strip[..., 3] = (strip[..., 3].astype(np.uint16) * tent[:, None] // 255).astype(
                np.uint8
            )
        write_png(strips_dir / im.name, strip)
        return {"name": im.name, "s_camera_m": s_cam, "row0": rows[0]}

    # Frames on every core: decoding, remapping and encoding release the GIL.
    records = [r for r in ordered_map(unwrap_one, registered_images(rec)) if r is not None]
    write_json(
        out_dir / "unwrap.json",
        {
            "px_per_m": px,
            "width_px": width_px,
            "perimeter_m": model.perimeter,
            "length_m": model.length,
            "section": model.section,
            "strips": records,
        },
    )
    log.info("unwrap: %d strips %d px around at %.3g px/mm", len(records), width_px, px / 1e3)
    return strips_dir
