"""Stage: SfM with the perspective views of each panorama as one rigid rig (000, 2.2).

The views of a panorama share its centre and differ by known rotations (`views.json`),
so they are a rig whose calibration is exact: the rig config is applied to the database
before matching, matching is sequential with rig verification, and the mapper (COLMAP's
incremental one, or the global one) keeps the intrinsics and the rig fixed. The model
of the views is then turned into one EQUIRECTANGULAR image per panorama (the panorama
camera of camera.json, every keypoint projected onto it), which is what the later stages
and the bench read: `sfm/model`; the model of the views stays in `sfm/rig_model`.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from .fileio import InputError, read_json, write_json
from .observed import load_camera
from .reproject import equirect_pixels
from .stage import is_done, mark_done, stage_key, timed

log = logging.getLogger(__name__)

NAME = "sfm"
confs: dict[str, dict[str, Any]] = {
    # overlap: panoramas ahead each view is matched with; expand_rig: match all views of
    # those panoramas with each other (COLMAP's expand_rig_images), not only the same view.
    "rig-sequential-incremental": {
        "mapper": "incremental",
        "overlap": 4,
        "expand_rig": False,
        "max_features": 4096,
        "first_octave": -1,
        "min_matches": 15,
    },
}
confs["rig-sequential-global"] = {**confs["rig-sequential-incremental"], "mapper": "global"}


def rig_config(views: dict[str, Any]) -> pycolmap.RigConfig:
    """The views as one rig: the first is the reference sensor, the others are turned
    from it by their rotations (no translation: one centre)."""
    names = list(views)
    ref = np.array(views[names[0]]["cam_from_rig_rotation"])
    cameras = []
    for i, name in enumerate(names):
        c = views[name]["camera"]
        cam = pycolmap.Camera(
            model=c["model"], width=c["width"], height=c["height"], params=c["params"]
        )
        rot = np.array(views[name]["cam_from_rig_rotation"]) @ ref.T
        cameras.append(
            pycolmap.RigConfigCamera(
                ref_sensor=i == 0,
                image_prefix=f"{name}/",
                cam_from_rig=None
                if i == 0
                else pycolmap.Rigid3d(pycolmap.Rotation3d(rot), np.zeros(3)),
                camera=cam,
            )
        )
    return pycolmap.RigConfig(cameras=cameras)


def _extract(conf: dict[str, Any], db: Path, views_dir: Path, views: dict[str, Any]) -> None:
    first = views[next(iter(views))]["camera"]
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = first["model"]
    reader.camera_params = ",".join(f"{p:.10g}" for p in first["params"])
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = conf["max_features"]
    extraction.sift.first_octave = conf["first_octave"]
    pycolmap.extract_features(
        db,
        views_dir,
        camera_mode=pycolmap.CameraMode.PER_FOLDER,
        reader_options=reader,
        extraction_options=extraction,
    )


def _match(conf: dict[str, Any], db: Path) -> None:
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = conf["overlap"]
    pairing.quadratic_overlap = False
    pairing.expand_rig_images = conf["expand_rig"]
    matching = pycolmap.FeatureMatchingOptions()
    matching.rig_verification = True
    # One centre: views of the same panorama have no parallax to verify.
    matching.skip_image_pairs_in_same_frame = True
    pycolmap.match_sequential(db, pairing_options=pairing, matching_options=matching)


def _map(conf: dict[str, Any], db: Path, views_dir: Path, models: Path) -> dict:
    if conf["mapper"] == "global":
        options = pycolmap.GlobalPipelineOptions()
        options.random_seed = 0
        options.mapper.refine_sensor_from_rig = False
        ba = options.mapper.bundle_adjustment
        ba.refine_focal_length = ba.refine_principal_point = ba.refine_extra_params = False
        return pycolmap.global_mapping(db, views_dir, models, options)
    options = pycolmap.IncrementalPipelineOptions()
    options.min_num_matches = conf["min_matches"]
    options.ba_refine_sensor_from_rig = False
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    options.random_seed = 0  # reproducible runs
    return pycolmap.incremental_mapping(db, views_dir, models, options=options)


def split_view_name(name: str) -> tuple[str, str]:
    """'front/000010.png' → ('front', '000010.png')."""
    view, _, frame = name.partition("/")
    return view, frame


def panorama_model(
    rec: pycolmap.Reconstruction, pano: pycolmap.Camera, views: dict[str, Any]
) -> pycolmap.Reconstruction:
    """One EQUIRECTANGULAR image per registered panorama, named as the frame, posed as
    the panorama camera, with every keypoint of its views projected onto it and the
    tracks carried over."""
    out = pycolmap.Reconstruction()
    camera = pycolmap.Camera(
        model="EQUIRECTANGULAR", width=pano.width, height=pano.height, params=pano.params
    )
    camera.camera_id = 1
    out.add_camera_with_trivial_rig(camera)
    by_frame: dict[str, list[pycolmap.Image]] = {}
    for i in rec.reg_image_ids():
        by_frame.setdefault(split_view_name(rec.images[i].name)[1], []).append(rec.images[i])
    new_index: dict[tuple[int, int], tuple[int, int]] = {}  # (image, point2D) → new
    for image_id, frame in enumerate(sorted(by_frame), start=1):
        keypoints, images = [], by_frame[frame]
        for im in images:
            view = split_view_name(im.name)[0]
            cam_from_pano = np.array(views[view]["cam_from_rig_rotation"])
            xy = np.array([p.xy for p in im.points2D]).reshape(-1, 2)
            rays = np.c_[rec.cameras[im.camera_id].cam_from_img(xy), np.ones(len(xy))]
            for k in range(len(xy)):
                new_index[(im.image_id, k)] = (image_id, len(keypoints) + k)
            keypoints.extend(equirect_pixels(pano, rays @ cam_from_pano))
        ref = images[0]
        view = split_view_name(ref.name)[0]
        cam_from_pano = np.array(views[view]["cam_from_rig_rotation"])
        pano_from_cam = pycolmap.Rigid3d(pycolmap.Rotation3d(cam_from_pano.T), np.zeros(3))
        pano_from_world = pano_from_cam * ref.cam_from_world()
        image = pycolmap.Image(
            name=frame,
            keypoints=np.array(keypoints).reshape(-1, 2),
            camera_id=1,
            image_id=image_id,
        )
        out.add_image_with_trivial_frame(image, pano_from_world)
    for pid, point in rec.points3D.items():
        track = pycolmap.Track()
        for el in point.track.elements:
            if (el.image_id, el.point2D_idx) in new_index:
                track.add_element(*new_index[(el.image_id, el.point2D_idx)])
        if track.length() >= 2:
            out.add_point3D_with_id(
                pid, pycolmap.Point3D(xyz=point.xyz, color=point.color, track=track)
            )
    return out


def main(conf: dict[str, Any], views_json: Path, camera_json: Path, out_dir: Path) -> Path:
    """Rig SfM on the views next to `views_json`; the panorama model goes to sfm/model."""
    out_dir = Path(out_dir)
    model_dir = out_dir / "sfm" / "model"
    views_dir = Path(views_json).parent / "views"
    key = stage_key(NAME, conf, {"views": views_json, "camera": camera_json})
    if is_done(out_dir, NAME, key):
        return model_dir
    info = read_json(views_json, "the reproject stage's views.json")
    views, frames = info["views"], info["frames"]
    if len(frames) < 3:
        raise InputError(f"{views_json}: {len(frames)} panorama(s); rig SfM needs at least 3")
    pano = load_camera(camera_json)
    work = out_dir / "sfm"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    db = work / "database.db"
    timings: dict[str, float] = {}
    with timed(timings, "extract"):
        _extract(conf, db, views_dir, views)
    with pycolmap.Database.open(db) as database:
        pycolmap.apply_rig_config([rig_config(views)], database)
    with timed(timings, "match"):
        _match(conf, db)
    (work / "models").mkdir()
    with timed(timings, "map"):
        models = _map(conf, db, views_dir, work / "models")
    sizes = sorted((r.num_reg_frames() for r in models.values()), reverse=True)
    record: dict[str, Any] = {
        "frames": len(frames),
        "models": sizes,
        "timings_s": timings,
        "mapper": conf["mapper"],
        "rig": {"views": list(views), "intrinsics": "fixed", "sensor_from_rig": "fixed"},
    }
    best = max(models.values(), key=lambda r: r.num_reg_frames(), default=None)
    if best is None:
        record.update(registered=[], registered_fraction=0.0)
        write_json(out_dir / "sfm.json", record)
        mark_done(out_dir, NAME, key, {"registered": 0})
        return model_dir
    (work / "rig_model").mkdir()
    best.write(work / "rig_model")
    model = panorama_model(best, pano, views)
    model_dir.mkdir(parents=True)
    model.write(model_dir)
    names = sorted(model.images[i].name for i in model.reg_image_ids())
    record.update(
        registered=names,
        registered_fraction=len(names) / len(frames),
        points=model.num_points3D(),
        registered_views=best.num_reg_images(),
    )
    write_json(out_dir / "sfm.json", record)
    log.info(
        "sfm: %d of %d panoramas registered (%d views), %d points",
        len(names),
        len(frames),
        best.num_reg_images(),
        model.num_points3D(),
    )
    mark_done(out_dir, NAME, key, {"registered": len(names)})
    return model_dir
