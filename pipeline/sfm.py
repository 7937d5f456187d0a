"""Stage: structure from motion with pycolmap on the extracted frames.

The calibration of camera.json is the prior (kept fixed unless the conf refines it),
frames are matched sequentially, and the incremental mapper (or GLOMAP's global mapper)
builds the model. When mapping splits into several models the largest is kept and the
split is recorded.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

import pycolmap

from .fileio import InputError, write_json
from .observed import load_camera
from .stage import is_done, mark_done, stage_key, timed

log = logging.getLogger(__name__)

NAME = "sfm"
confs: dict[str, dict[str, Any]] = {
    # Inside a pipe the camera moves forward and sees its own LEDs' glare, so two COLMAP
    # defaults are relaxed. abs_pose_min_inliers: registering a frame needs this many
    # 2D-3D inliers (COLMAP: 30); 15 bridges frames near the wall (copper preset: 23-50
    # inliers between neighbours). init_forward: the largest forward share of the motion
    # of an initial pair (COLMAP: 0.95, which refuses most pairs in a pipe), with a
    # smaller least triangulation angle for it (6° instead of 16°).
    "sequential-incremental": {
        "mapper": "incremental",
        "overlap": 10,
        "max_features": 4096,
        "refine_intrinsics": False,
        "min_matches": 15,
        "abs_pose_min_inliers": 15,
        "init_forward": 0.999,
        "init_min_angle_deg": 6.0,
        "first_octave": -1,
    },
}
confs["sequential-global"] = {**confs["sequential-incremental"], "mapper": "global"}


def _extract(conf: dict[str, Any], db: Path, frames: Path, camera: pycolmap.Camera) -> None:
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera.model.name
    reader.camera_params = ",".join(f"{p:.10g}" for p in camera.params)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = conf["max_features"]
    # -1 (COLMAP's default) doubles the image first: 3x slower than 0, but on the copper
    # preset 0 lost the small features that hold the reconstruction together.
    extraction.sift.first_octave = conf["first_octave"]
    pycolmap.extract_features(
        db,
        frames,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
    )


def _map(conf: dict[str, Any], db: Path, frames: Path, models: Path) -> dict:
    if conf["mapper"] == "global":
        return pycolmap.global_mapping(db, frames, models)
    options = pycolmap.IncrementalPipelineOptions()
    options.min_num_matches = conf["min_matches"]
    refine = conf["refine_intrinsics"]
    options.ba_refine_focal_length = refine
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = refine
    options.mapper.abs_pose_refine_focal_length = refine
    options.mapper.abs_pose_refine_extra_params = refine
    options.mapper.abs_pose_min_num_inliers = conf["abs_pose_min_inliers"]
    options.mapper.abs_pose_min_inlier_ratio = 0.1
    options.mapper.init_max_forward_motion = conf["init_forward"]
    options.mapper.init_min_tri_angle = conf["init_min_angle_deg"]
    options.random_seed = 0  # reproducible runs
    return pycolmap.incremental_mapping(db, frames, models, options=options)


def main(conf: dict[str, Any], frames: Path, camera_json: Path, out_dir: Path) -> Path:
    """Reconstruct the frames; the largest model (no scale yet) goes to `sfm/model`."""
    out_dir = Path(out_dir)
    sparse = out_dir / "sfm" / "model"
    key = stage_key(NAME, conf, {"frames": frames, "camera": camera_json})
    if is_done(out_dir, NAME, key):
        log.info("sfm: done already")
        return sparse
    camera = load_camera(camera_json)
    work = out_dir / "sfm"
    shutil.rmtree(work, ignore_errors=True)
    (work / "models").mkdir(parents=True)  # every model the mapper makes
    db = work / "database.db"
    n_frames = len(list(Path(frames).glob("*.png")))
    if n_frames < 2:
        raise InputError(f"{frames}: {n_frames} frame(s); SfM needs at least 2")
    timings: dict[str, float] = {}
    with timed(timings, "extract"):
        _extract(conf, db, frames, camera)
    with timed(timings, "match"):
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = conf["overlap"]
        pycolmap.match_sequential(db, pairing_options=pairing)
    with timed(timings, "map"):
        models = _map(conf, db, frames, work / "models")
    sizes = sorted(((rec.num_reg_images(), i) for i, rec in models.items()), reverse=True)
    info: dict[str, Any] = {
        "frames": n_frames,
        "models": [s for s, _ in sizes],
        "timings_s": timings,
        "mapper": conf["mapper"],
    }
    if not sizes:
        info.update(registered=[], registered_fraction=0.0)
        write_json(out_dir / "sfm.json", info)
        log.warning("sfm: no model could be built from %d frames", n_frames)
        mark_done(out_dir, NAME, key, {"registered": 0})
        return sparse
    best = models[sizes[0][1]]
    if len(sizes) > 1:
        log.warning(
            "sfm: mapping split into %d models %s; keeping the largest",
            len(sizes),
            [s for s, _ in sizes],
        )
    shutil.rmtree(sparse, ignore_errors=True)
    sparse.mkdir(parents=True)
    best.write(sparse)
    names = sorted(best.images[i].name for i in best.reg_image_ids())
    info.update(
        registered=names, registered_fraction=len(names) / n_frames, points=best.num_points3D()
    )
    write_json(out_dir / "sfm.json", info)
    log.info(
        "sfm: %d of %d frames registered, %d points", len(names), n_frames, best.num_points3D()
    )
    mark_done(out_dir, NAME, key, {"registered": len(names)})
    return sparse
