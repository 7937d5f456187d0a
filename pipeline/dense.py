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
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from formats.errors import InputError
from formats.files import read_json_object, write_json, write_npy
from formats.images import read_png, write_png
from formats.layout import DATASET, RUN
from formats.observed import read_inspection

from .colmap_model import poses_by_name, read_model
from .stage import Observed, Produced, StageConf
from .stereo import baseline_angle_deg, pair_depth, rect_extrinsic

log = logging.getLogger(__name__)

NAME = "dense"
INPUTS = {
    "views_json": Produced("views.json"),
    "views": Produced("views"),
    "sparse": Produced(RUN.sparse),
    "inspection": Observed(DATASET.inspection),
}
OUTPUTS = ("dense",)


class Conf(StageConf):
    """baseline_sizes / max_baseline_sizes: the partner panorama's distance, in pipe
    sizes; min_angle_deg: the least angle between a view's axis and the baseline;
    depth_sizes: the depths kept; block: SGBM's block size. subpixel_rounds: rounds of
    stereo.refine_disparity after SGBM (0: SGBM's own sub-pixel step); it fixes SGBM's
    pull to integers on a clean slanted plane (tests), but on rendered brick-well it made
    the mesh worse (render noise and video compression outweigh the bias there)."""

    baseline_sizes: float = Field(0.08, gt=0)
    max_baseline_sizes: float = Field(0.25, gt=0)
    min_angle_deg: float = Field(60.0, ge=0, le=90)
    depth_sizes: tuple[float, float] = (0.2, 2.0)
    block: int = Field(5, ge=1)
    subpixel_rounds: int = Field(0, ge=0)


confs = {"sgbm": Conf()}


def view_pose(world_from_pano: np.ndarray, cam_from_rig: np.ndarray) -> np.ndarray:
    """world_from_view for a view turned by cam_from_rig from the panorama camera."""
    m = world_from_pano.copy()
    m[:3, :3] = world_from_pano[:3, :3] @ np.asarray(cam_from_rig).T
    return m


def partners(poses: dict[str, np.ndarray], min_b: float, max_b: float) -> list[tuple[str, str]]:
    """(frame, partner): the first later panorama at least min_b away, if within max_b."""
    names = list(poses)
    centres = np.array([poses[n][:3, 3] for n in names])
    out = []
    for i, name in enumerate(names):
        d = np.linalg.norm(centres[i + 1 :] - centres[i], axis=1)
        far = np.flatnonzero(d >= min_b)
        if len(far) and d[far[0]] <= max_b:
            out.append((name, names[i + 1 + far[0]]))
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
    views = read_json_object(inputs["views_json"], "the reproject stage's views.json")["views"]
    poses = poses_by_name(read_model(inputs["sparse"]))
    jobs = stereo_jobs(poses, views, conf, size)
    if not jobs:
        raise InputError(
            f"{inputs['sparse']}: no pair of panoramas {conf.baseline_sizes}-"
            f"{conf.max_baseline_sizes} pipe sizes apart with a view across the baseline"
        )
    shutil.rmtree(dense, ignore_errors=True)
    (dense / "depth").mkdir(parents=True)
    z_range = (conf.depth_sizes[0] * size, conf.depth_sizes[1] * size)
    records, views_dir = [], inputs["views"]
    for a, b, view in jobs:
        cam_from_rig = views[view]["cam_from_rig_rotation"]
        depth, colour, pair = pair_depth(
            read_png(views_dir / view / a),
            read_png(views_dir / view / b),
            intrinsics(views[view]["camera"]),
            view_pose(poses[a], cam_from_rig),
            view_pose(poses[b], cam_from_rig),
            z_range,
            conf.block,
            conf.subpixel_rounds,
        )
        stem = f"{Path(a).stem}-{view}"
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
    valid = float(np.mean([r["valid_fraction"] for r in records]))
    write_json(
        dense / "depths.json",
        {"path": "cpu-sgbm", "z_range_m": list(z_range), "depths": records},
    )
    log.info("dense: %d depth maps, %.0f %% of pixels with depth", len(records), 100 * valid)
    return dense
