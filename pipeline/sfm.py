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
    # smaller least triangulation angle for it (6° instead of 16°). tri_min_angle_deg: the
    # least angle to triangulate and keep a point (COLMAP: 1.5°); moving forward down a
    # pipe, the wall ahead is seen under small angles, and at 1.5° the box-oil preset
    # split into two models at its second bend (363 + 216 frames); at 0.75° with more
    # registration trials (max_reg_trials, COLMAP: 3) it holds 560 of 562.
    "sequential-incremental": {
        "mapper": "incremental",
        "overlap": 10,
        "max_features": 4096,
        "refine_intrinsics": False,
        "min_matches": 15,
        "abs_pose_min_inliers": 15,
        "init_forward": 0.999,
        "init_min_angle_deg": 6.0,
        "tri_min_angle_deg": 0.75,
        "max_reg_trials": 6,
        "first_octave": -1,
        "fill_rounds": 2,
        "fill_max_frames": 200,
    },
}
confs["sequential-global"] = {**confs["sequential-incremental"], "mapper": "global"}


def _extract(
    conf: dict[str, Any], db: Path, frames: Path, camera: pycolmap.Camera, names: list[str]
) -> None:
    """Features of the frames (only `names` when given: frames added to the database)."""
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
        image_names=names,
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
    options.triangulation.min_angle = conf["tri_min_angle_deg"]
    options.mapper.filter_min_tri_angle = conf["tri_min_angle_deg"]
    options.mapper.max_reg_trials = conf["max_reg_trials"]
    options.random_seed = 0  # reproducible runs
    return pycolmap.incremental_mapping(db, frames, models, options=options)


def gaps(all_names: list[str], model_of: dict[str, int], margin: int = 1) -> list[tuple]:
    """Video-index ranges to fill: around every place where neighbouring extracted frames
    do not lie in one model (a split between models, or frames in none), from `margin`
    extracted frames before it to `margin` after."""
    idx = sorted(int(Path(n).stem) for n in all_names)
    label = [model_of.get(f"{k:06d}.png", -1) for k in idx]
    out = []
    for k in range(len(idx) - 1):
        if label[k] != label[k + 1] or label[k] == -1:
            lo = idx[max(0, k - margin)]
            hi = idx[min(len(idx) - 1, k + 1 + margin)]
            if out and lo <= out[-1][1]:
                out[-1] = (out[-1][0], hi)
            else:
                out.append((lo, hi))
    return out


def fill_gaps(video: Path, frames: Path, ranges: list[tuple[int, int]], limit: int) -> list[str]:
    """Write every video frame inside the ranges that is not extracted yet; their names."""
    import av

    from .fileio import write_image

    wanted = {k for lo, hi in ranges for k in range(lo, hi + 1)}
    wanted = {k for k in wanted if not (Path(frames) / f"{k:06d}.png").exists()}
    wanted = set(sorted(wanted)[:limit])
    added = []
    with av.open(str(video)) as container:
        for k, frame in enumerate(container.decode(video=0)):
            if k in wanted:
                write_image(Path(frames) / f"{k:06d}.png", frame.to_ndarray(format="rgb24"))
                added.append(f"{k:06d}.png")
            if wanted and k > max(wanted):
                break
    return added


def main(
    conf: dict[str, Any], frames: Path, camera_json: Path, out_dir: Path, video: Path | None = None
) -> Path:
    """Reconstruct the frames; the largest model (no scale yet) goes to `sfm/model`.

    Where mapping leaves frames out (the model splits, or frames fail to register) and
    the video is given, the video frames between the registered ones around each gap are
    added, matched and mapping runs again (`fill_rounds` times at most): denser frames
    where the scene is hard, as 000 and 001 advise for shaky footage.
    """
    out_dir = Path(out_dir)
    sparse = out_dir / "sfm" / "model"
    # The frames stage's record, not the folder: gap filling adds frames to the folder.
    listing = Path(frames).parent / "frames.json"
    inputs = {"frames": listing if listing.is_file() else frames, "camera": camera_json}
    if video is not None:
        inputs["video"] = video
    key = stage_key(NAME, conf, inputs)
    if is_done(out_dir, NAME, key):
        log.info("sfm: done already")
        return sparse
    camera = load_camera(camera_json)
    work = out_dir / "sfm"
    shutil.rmtree(work, ignore_errors=True)
    db = work / "database.db"
    work.mkdir(parents=True)
    n_frames = len(list(Path(frames).glob("*.png")))
    if n_frames < 2:
        raise InputError(f"{frames}: {n_frames} frame(s); SfM needs at least 2")
    timings: dict[str, float] = {"extract": 0.0, "match": 0.0, "map": 0.0}
    filled: list[str] = []
    new_names: list[str] = []
    for round_ in range(conf["fill_rounds"] + 1):
        with timed(timings, "_step"):
            _extract(conf, db, frames, camera, new_names)
        timings["extract"] += timings.pop("_step")
        with timed(timings, "_step"):
            pairing = pycolmap.SequentialPairingOptions()
            pairing.overlap = conf["overlap"]
            pycolmap.match_sequential(db, pairing_options=pairing)
        timings["match"] += timings.pop("_step")
        models_dir = work / f"models-{round_}"
        models_dir.mkdir()
        with timed(timings, "_step"):
            models = _map(conf, db, frames, models_dir)
        timings["map"] += timings.pop("_step")
        names = sorted(p.name for p in Path(frames).glob("*.png"))
        best = max(models.values(), key=lambda r: r.num_reg_images(), default=None)
        model_of = {r.images[i].name: m for m, r in models.items() for i in r.reg_image_ids()}
        todo = gaps(names, model_of) if best else []
        if not todo or video is None or round_ == conf["fill_rounds"]:
            break
        new_names = fill_gaps(video, frames, todo, conf["fill_max_frames"])
        if not new_names:
            break
        filled += new_names
        log.info(
            "sfm: %d models %s; adding %d video frames in %d gap(s)",
            len(models),
            sorted((r.num_reg_images() for r in models.values()), reverse=True),
            len(new_names),
            len(todo),
        )
    n_frames = len(list(Path(frames).glob("*.png")))
    sizes = sorted((r.num_reg_images() for r in models.values()), reverse=True)
    info: dict[str, Any] = {
        "frames": n_frames,
        "models": sizes,
        "filled_frames": filled,
        "timings_s": timings,
        "mapper": conf["mapper"],
    }
    if best is None:
        info.update(registered=[], registered_fraction=0.0)
        write_json(out_dir / "sfm.json", info)
        log.warning("sfm: no model could be built from %d frames", n_frames)
        mark_done(out_dir, NAME, key, {"registered": 0})
        return sparse
    if len(sizes) > 1:
        log.warning("sfm: mapping split into %d models %s; keeping the largest", len(sizes), sizes)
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
