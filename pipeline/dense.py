"""Stage: depth maps of the side-looking views from neighbouring panoramas (CPU).

For each registered panorama, the partner is the next one at least `baseline_sizes`
pipe sizes further along the path; every view that looks across that baseline (at
least `min_angle_deg` from it: the views at the wall, not those along the pipe, whose
epipole lies inside the image) is rectified with the same view of the partner and
matched by SGBM (`stereo.py`). Depths are kept only between `depth_sizes` of the pipe's
size (from inspection.json). Each depth map, its colour and its rectified camera go to
`dense/` for the fusion stage.
"""

from __future__ import annotations

import logging
import math
import shutil
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from formats.errors import InputError
from formats.files import read_json_object, write_json, write_npy
from formats.images import read_png, write_png
from formats.layout import DATASET, RUN
from formats.observed import read_camera, read_inspection

from .colmap_model import poses_by_name, read_model
from .equirect import equirect_to_views, remap_tables, view_maps
from .stage import Observed, Produced, StageConf
from .stereo import (
    RectifiedPair,
    baseline_angle_deg,
    camera_shading,
    flatten_shading,
    pair_depth,
    rect_extrinsic,
    rectified_depth,
    ring_rotations,
    static_pixels,
)

log = logging.getLogger(__name__)

NAME = "dense"
INPUTS = {
    "views_json": Produced("views.json"),
    "views": Produced("views"),
    "sparse": Produced(RUN.sparse),
    "inspection": Observed(DATASET.inspection),
    "frames": Produced(RUN.frames),
    "camera": Produced(RUN.camera),
}
OUTPUTS = ("dense",)
MASK_FRAMES = 40  # panoramas the parts riding with the camera are found from


class Conf(StageConf):
    """baseline_sizes / max_baseline_sizes: the partner panorama's distance, in pipe
    sizes; min_angle_deg: the least angle between a view's axis and the baseline;
    depth_sizes: the depths kept; block: SGBM's block size. subpixel_rounds: rounds of
    stereo.refine_disparity after SGBM (0: SGBM's own sub-pixel step); it fixes SGBM's
    pull to integers on a clean slanted plane (tests), but on rendered brick-well it made
    the mesh worse (render noise and video compression outweigh the bias there).
    views: "reprojected" matches the reproject stage's views; "ring" cuts `ring_views`
    views square to each baseline, turned about it in equal steps, straight from the two
    panoramas (already rectified, one resampling), `ring_fov_deg` wide around the path
    and `ring_along_deg` along it (default: as wide), with what rides with the camera
    (`stereo.static_pixels`: a crawler's body) masked out; views that are mostly mask
    (`ring_min_valid`) are skipped; each panorama is paired with its first
    `ring_partners` partners (two did not help on cement-reducer: F 0.688 either way).
    ring_width_px: a panorama wider than this is shrunk to it (pixel areas averaged)
    before its ring views are cut, so that SGBM's block and penalties, set in pixels,
    cover as much wall as at that width (None: the panorama's own pixel).
    flatten (ring views only; on in `sgbm-ring`): the views are matched after dividing
    each panorama by the light that rides with the camera (`stereo.camera_shading`: the
    LEDs' fall-off and their highlight), which SGBM otherwise matches where the wall is
    faint. Same SfM and frames, F before / after: pvc-drain 0.638 / 0.791, cement-reducer
    0.800 / 0.942, the stitched square-well 0.945 / 0.946, brick-well 0.988 / 0.986."""

    baseline_sizes: float = Field(0.08, gt=0)
    max_baseline_sizes: float = Field(0.25, gt=0)
    min_angle_deg: float = Field(60.0, ge=0, le=90)
    depth_sizes: tuple[float, float] = (0.2, 2.0)
    block: int = Field(5, ge=1)
    subpixel_rounds: int = Field(0, ge=0)
    views: Literal["reprojected", "ring"] = "reprojected"
    ring_views: int = Field(8, ge=1)
    ring_fov_deg: float = Field(90.0, gt=0, lt=180)
    ring_along_deg: float | None = Field(None, gt=0, lt=180)
    ring_min_valid: float = Field(0.2, ge=0, le=1)
    ring_partners: int = Field(1, ge=1)
    ring_width_px: int | None = Field(None, ge=64)
    flatten: bool = False

    @model_validator(mode="after")
    def _flatten_the_ring(self) -> Conf:
        if self.flatten and self.views != "ring":
            raise ValueError("flatten: only the ring views are flattened; set views = 'ring'")
        return self


# The ring's pixel at 1920 columns (000's presets render there): on panoramas of 3840×1920
# it kept F (brick-well 0.995 → 0.993) or raised it (pvc-drain's first 40 frames 0.932 →
# 0.964) at a third to a quarter of the dense stage's and the fusion's time.
confs = {"sgbm": Conf(), "sgbm-ring": Conf(views="ring", flatten=True, ring_width_px=1920)}


def view_pose(world_from_pano: np.ndarray, cam_from_rig: np.ndarray) -> np.ndarray:
    """world_from_view for a view turned by cam_from_rig from the panorama camera."""
    m = world_from_pano.copy()
    m[:3, :3] = world_from_pano[:3, :3] @ np.asarray(cam_from_rig).T
    return m


def partners(
    poses: dict[str, np.ndarray], min_b: float, max_b: float, count: int = 1
) -> list[tuple[str, str]]:
    """(frame, partner): the first `count` later panoramas at least min_b away, those
    within max_b."""
    names = list(poses)
    centres = np.array([poses[n][:3, 3] for n in names])
    out = []
    for i, name in enumerate(names):
        d = np.linalg.norm(centres[i + 1 :] - centres[i], axis=1)
        far = np.flatnonzero(d >= min_b)[:count]
        out += [(name, names[i + 1 + j]) for j in far if d[j] <= max_b]
    return out


def stereo_jobs(
    poses: dict[str, np.ndarray], views: dict[str, Any], conf: Conf, size: float
) -> list[tuple[str, str, str]]:
    """(frame, partner, view) of every pair of views to match."""
    jobs = []
    pairs = partners(poses, conf.baseline_sizes * size, conf.max_baseline_sizes * size)
    for a, b in pairs:
        for view, v in views.items():
            axis = view_pose(poses[a], v["cam_from_rig_rotation"])[:3, 2]
            if baseline_angle_deg(axis, poses[a][:3, 3], poses[b][:3, 3]) >= conf.min_angle_deg:
                jobs.append((a, b, view))
    return jobs


def intrinsics(camera: dict[str, Any]) -> np.ndarray:
    fx, fy, cx, cy = camera["params"]
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    dense = Path(out_dir) / "dense"
    size = read_inspection(inputs["inspection"]).size
    poses = poses_by_name(read_model(inputs["sparse"]))
    z_range = (conf.depth_sizes[0] * size, conf.depth_sizes[1] * size)
    depths = ring_depths if conf.views == "ring" else view_depths
    records = []
    for n, (stem, a, b, view, depth, colour, pair) in enumerate(
        depths(conf, inputs, poses, size, z_range)
    ):
        if n == 0:  # the inputs are good: an earlier run's depth maps can go
            shutil.rmtree(dense, ignore_errors=True)
            (dense / "depth").mkdir(parents=True)
        write_npy(dense / "depth" / f"{stem}.npy", depth)
        write_png(dense / "depth" / f"{stem}.png", colour)
        records.append(
            {
                "name": stem,
                "frame": a,
                "partner": b,
                "view": view,
                "baseline_m": pair.baseline,
                "valid_fraction": float((depth > 0).mean()),
                "intrinsic": pair.K.tolist(),
                "rect_from_world": rect_extrinsic(pair).tolist(),
            }
        )
    if not records:
        raise InputError(
            f"{inputs['sparse']}: no pair of panoramas {conf.baseline_sizes}-"
            f"{conf.max_baseline_sizes} pipe sizes apart with a view across the baseline"
        )
    valid = float(np.mean([r["valid_fraction"] for r in records]))
    write_json(
        dense / "depths.json",
        {
            "path": "cpu-sgbm",
            "z_range_m": list(z_range),
            "views": conf.views,
            "flatten": conf.flatten,
            "depths": records,
        },
    )
    log.info("dense: %d depth maps, %.0f %% of pixels with depth", len(records), 100 * valid)
    return dense


def view_depths(conf: Conf, inputs: dict[str, Path], poses: dict, size: float, z_range):
    """(stem, frame, partner, view, depth, colour, pair) of the reproject stage's views."""
    views = read_json_object(inputs["views_json"], "the reproject stage's views.json")["views"]
    for a, b, view in stereo_jobs(poses, views, conf, size):
        cam_from_rig = views[view]["cam_from_rig_rotation"]
        depth, colour, pair = pair_depth(
            read_png(inputs["views"] / view / a),
            read_png(inputs["views"] / view / b),
            intrinsics(views[view]["camera"]),
            view_pose(poses[a], cam_from_rig),
            view_pose(poses[b], cam_from_rig),
            z_range,
            conf.block,
            conf.subpixel_rounds,
        )
        yield f"{Path(a).stem}-{view}", a, b, view, depth, colour, pair


def ring_depths(conf: Conf, inputs: dict[str, Path], poses: dict, size: float, z_range):
    """(stem, frame, partner, view, depth, colour, pair) of rings of views cut straight
    from the panoramas, square to each baseline (Conf.views = "ring")."""
    pano, read = shrunk_reader(read_camera(inputs["camera"]), conf.ring_width_px)
    frames = Path(inputs["frames"])
    names = list(poses)
    sample = names[:: max(1, len(names) // MASK_FRAMES)]
    sampled = [read(frames / n) for n in sample]
    still = static_pixels(sampled)
    log.info("dense: %.1f %% of the panorama rides with the camera", 100 * still.mean())
    shade = camera_shading(sampled) if conf.flatten else None
    del sampled
    pairs = partners(
        poses, conf.baseline_sizes * size, conf.max_baseline_sizes * size, conf.ring_partners
    )
    for a, b in pairs:
        images = read(frames / a), read(frames / b)
        rings = ring_pair(conf, pano, images, (poses[a], poses[b]), (still, shade), z_range)
        for k, depth, pair, colour in rings:
            yield f"{Path(a).stem}-{Path(b).stem}-ring{k}", a, b, f"ring{k}", depth, colour, pair


def shrunk_reader(pano, width_px: int | None):
    """(the panorama camera, read(path) -> the panorama), both shrunk to `width_px` where
    the panorama is wider (pixel areas averaged)."""
    if width_px is None or pano.width <= width_px:
        return pano, read_png
    import cv2
    import pycolmap

    size = (width_px, round(pano.height * width_px / pano.width))
    log.info("dense: ring views cut from the panoramas shrunk to %d×%d", *size)
    # An equirectangular camera has no parameters but its size (pycolmap's rescale
    # aborts on it).
    small = pycolmap.Camera(model="EQUIRECTANGULAR", width=size[0], height=size[1], params=[])
    return small, lambda path: cv2.resize(read_png(path), size, interpolation=cv2.INTER_AREA)


def ring_pair(conf: Conf, pano, images, poses, camera_fixed: tuple, z_range):
    """(k, depth, pair, colour) of the ring views of two panoramas (world_from_cam
    poses). camera_fixed: (still, shade), what rides with the camera: the views that are
    mostly `still` are left out, and with a `shade` (camera_shading) the views are matched
    flattened by it (the colour stays as seen)."""
    cam = ring_camera(pano, conf.ring_along_deg or conf.ring_fov_deg, conf.ring_fov_deg)
    w, h = cam.width, cam.height  # pixel centres at integers below (OpenCV, Open3D)
    K = np.array([[cam.params[0], 0, w / 2 - 0.5], [0, cam.params[1], h / 2 - 0.5], [0, 0, 1.0]])
    (ra, ca), (rb, cb) = ((p[:3, :3], p[:3, 3]) for p in poses)
    still, shade = camera_fixed
    matched = images if shade is None else [flatten_shading(img, shade) for img in images]
    stacked = [np.dstack([img, still.astype(np.uint8) * 255]) for img in matched]
    for k, rect in enumerate(ring_rotations(cb - ca, ring_reference(ra, cb - ca), conf.ring_views)):
        tables = [remap_tables({"v": view_maps(pano, cam, rect.T @ r)}) for r in (ra, rb)]
        left, right = (
            equirect_to_views(img, t)["v"] for img, t in zip(stacked, tables, strict=True)
        )
        valid = left[..., 3] < 128
        if valid.mean() < conf.ring_min_valid:
            continue
        pair = RectifiedPair(
            np.ascontiguousarray(left[..., :3]),
            np.ascontiguousarray(right[..., :3]),
            valid,
            K,
            rect,
            ca,
            float(np.linalg.norm(cb - ca)),
        )
        colour = pair.left if shade is None else equirect_to_views(images[0], tables[0])["v"]
        yield k, rectified_depth(pair, z_range, conf.block, conf.subpixel_rounds), pair, colour


def ring_camera(pano, along_deg: float, around_deg: float):
    """A ring view's PINHOLE camera at the panorama's pixel density (a 90° view is a
    quarter of its width): `along_deg` across its x (the baseline), `around_deg` its y."""
    import pycolmap

    f = pano.width / 8
    w, h = (round(2 * f * math.tan(math.radians(a) / 2)) for a in (along_deg, around_deg))
    return pycolmap.Camera(model="PINHOLE", width=w, height=h, params=[f, f, w / 2, h / 2])


def ring_reference(world_from_cam: np.ndarray, baseline: np.ndarray) -> np.ndarray:
    """The direction the first ring view turns from: of the panorama camera's up (−y),
    forward (z) and right (x), the one most square to the baseline (up for a camera
    pushed along a pipe, forward for one lowered down a shaft, whose up lies along the
    baseline and would leave the ring's start ill-defined). The ring then keeps the
    camera's own views' directions. On the stitched square well this did not change F
    (0.769 against 0.766 starting from the up made square to the baseline)."""
    axes = [-world_from_cam[:, 1], world_from_cam[:, 2], world_from_cam[:, 0]]
    b = baseline / np.linalg.norm(baseline)
    return min(axes, key=lambda a: abs(a @ b))
