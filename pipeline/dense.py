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
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from .fileio import InputError, read_image, read_json, write_image, write_json
from .observed import load_inspection
from .stage import is_done, mark_done, stage_key
from .stereo import baseline_angle_deg, pair_depth, rect_extrinsic

log = logging.getLogger(__name__)

NAME = "dense"
confs: dict[str, dict[str, Any]] = {
    "sgbm": {
        "baseline_sizes": 0.08,
        "max_baseline_sizes": 0.25,
        "min_angle_deg": 60.0,
        "depth_sizes": [0.2, 2.0],
        "block": 5,
        # Rounds of stereo.refine_disparity after SGBM (0: SGBM's own sub-pixel step). It
        # fixes SGBM's pull to integers on a clean slanted plane (tests), but on rendered
        # brick-well it made the mesh worse (accuracy median 1.7 mm against 1.0 mm, F-score
        # 0.98 against 0.99): render noise and video compression outweigh the bias there.
        "subpixel_rounds": 0,
    },
}


def panorama_poses(rec: pycolmap.Reconstruction) -> dict[str, np.ndarray]:
    """frame name → 4×4 world_from_cam of the panorama camera."""
    out = {}
    for i in rec.reg_image_ids():
        m = np.eye(4)
        m[:3] = rec.images[i].cam_from_world().inverse().matrix()
        out[rec.images[i].name] = m
    return dict(sorted(out.items()))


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
    poses: dict[str, np.ndarray], views: dict[str, Any], conf: dict[str, Any], size: float
) -> list[tuple[str, str, str]]:
    """(frame, partner, view) of every pair of views to match."""
    jobs = []
    pairs = partners(poses, conf["baseline_sizes"] * size, conf["max_baseline_sizes"] * size)
    for a, b in pairs:
        for view, v in views.items():
            axis = view_pose(poses[a], v["cam_from_rig_rotation"])[:3, 2]
            if baseline_angle_deg(axis, poses[a][:3, 3], poses[b][:3, 3]) >= conf["min_angle_deg"]:
                jobs.append((a, b, view))
    return jobs


def intrinsics(camera: dict[str, Any]) -> np.ndarray:
    fx, fy, cx, cy = camera["params"]
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def main(
    conf: dict[str, Any], views_json: Path, sparse: Path, inspection_json: Path, out_dir: Path
) -> Path:
    out_dir = Path(out_dir)
    dense = out_dir / "dense"
    inputs = {"views": views_json, "sparse": sparse, "inspection": inspection_json}
    key = stage_key(NAME, conf, inputs)
    if is_done(out_dir, NAME, key):
        return dense
    size = load_inspection(inspection_json).size
    views = read_json(views_json, "the reproject stage's views.json")["views"]
    poses = panorama_poses(pycolmap.Reconstruction(str(sparse)))
    jobs = stereo_jobs(poses, views, conf, size)
    if not jobs:
        raise InputError(
            f"{sparse}: no pair of panoramas {conf['baseline_sizes']}-"
            f"{conf['max_baseline_sizes']} pipe sizes apart with a view across the baseline"
        )
    (dense / "depth").mkdir(parents=True, exist_ok=True)
    z_range = (conf["depth_sizes"][0] * size, conf["depth_sizes"][1] * size)
    records, views_dir = [], Path(views_json).parent / "views"
    for a, b, view in jobs:
        cam_from_rig = views[view]["cam_from_rig_rotation"]
        depth, colour, pair = pair_depth(
            read_image(views_dir / view / a),
            read_image(views_dir / view / b),
            intrinsics(views[view]["camera"]),
            view_pose(poses[a], cam_from_rig),
            view_pose(poses[b], cam_from_rig),
            z_range,
            conf["block"],
            conf["subpixel_rounds"],
        )
        stem = f"{Path(a).stem}-{view}"
        np.save(dense / "depth" / f"{stem}.npy", depth)
        write_image(dense / "depth" / f"{stem}.png", colour)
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
    mark_done(out_dir, NAME, key, {"depths": len(records), "valid_fraction": valid})
    return dense
