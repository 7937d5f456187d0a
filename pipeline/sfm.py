"""Stage: structure from motion with pycolmap on the extracted frames.

The calibration of camera.json is the prior (kept fixed unless the conf refines it),
frames are matched sequentially, and the incremental mapper (or GLOMAP's global mapper)
builds the model. When mapping splits into several models the largest is kept and the
split is recorded. The images SfM saw (the extracted frames, linked, and any frames it
added from the video) stay in `sfm/images/`, which later stages read with the model.
"""

from __future__ import annotations

import logging
import math
import shutil
from pathlib import Path
from typing import Literal

import numpy as np
import pycolmap
from pydantic import Field

from formats.errors import InputError
from formats.files import write_json
from formats.images import read_png, write_png
from formats.layout import DATASET, RUN
from formats.names import frame_index, frame_name, frame_names
from formats.observed import read_camera
from formats.threads import held_to, ordered_map
from formats.video import read_frames

from .colmap_model import camera_centres, link_frames, registered_images, rotation_angles
from .stage import Observed, Produced, StageConf, timed

log = logging.getLogger(__name__)

NAME = "sfm"
INPUTS = {
    "frames": Produced(RUN.frames),
    "camera": Produced(RUN.camera),
    "video": Observed(DATASET.video),
}
OUTPUTS = (f"{RUN.sfm}/model", f"{RUN.sfm}/images", RUN.sfm_record)


class Conf(StageConf):
    """Inside a pipe the camera moves forward and sees its own LEDs' glare, so some COLMAP
    defaults are relaxed.

    abs_pose_min_inliers: registering a frame needs this many 2D-3D inliers (COLMAP: 30);
    15 bridges frames near the wall (copper preset: 23-50 inliers between neighbours).
    init_forward: the largest forward share of the motion of an initial pair (COLMAP:
    0.95, which refuses most pairs in a pipe), with a smaller least triangulation angle for
    it (init_min_angle_deg, COLMAP 16°). tri_min_angle_deg: the least angle to triangulate
    and keep a point (COLMAP: 1.5°); moving forward down a pipe the wall ahead is seen
    under small angles, and at 1.5° the box-oil preset split in two at its second bend;
    at 0.75° with more registration trials (max_reg_trials, COLMAP: 3) it holds in one.
    first_octave: -1 (COLMAP's default) doubles the image first: 3x slower than 0, but on
    the copper preset 0 lost the small features that hold the reconstruction together.
    detect_scale: the detection copies are resized by this factor before SIFT (which then
    doubles them at first_octave -1), and the keypoints are scaled back into the frame:
    0.75 detects on 1.5 times the frame, between the two octaves' costs.
    extractor: "colmap" (pycolmap's SIFT) or "opencv": OpenCV's SIFT on the same
    detection copies (doubled first octave too), written into COLMAP's database as
    COLMAP writes its own (RootSIFT bytes; `opencv_sift`), matched and mapped alike;
    opencv_contrast: its contrast threshold (OpenCV's default 0.04 is COLMAP's peak
    threshold in value but found a third fewer features on copper frames). Per frame
    OpenCV's is about 2.8 times faster on this machine; see docs/videoscope-unwrap.md
    (Cost) for what it does to a whole run.
    fill_rounds / fill_max_frames: gap filling (see `main`).
    guided_fallback: where frames are in no model and the video has no frame left to add
    around them, the pairs with such a frame are matched again under their two-view
    geometry (COLMAP's guided matching) and mapping goes on from the largest model; the
    result is kept where it registers more frames. On `tiny` at 4 spp, seed 18, 14 of 20
    frames became 20 of 20. Not matching guided from the start: at seeds 13-17, where
    every frame registers without it, guided matching of every pair raised the ATE from
    0.06-0.32 mm to 0.32-0.50 mm. Frames in another model than the largest (a split) are
    left to joining (`join_window`): matching again every pair with a frame outside the
    largest model cost stress-stainless-shake 213 s of matching instead of 35 s for one
    frame more. guided_max_share: not tried where the pairs to match again are more than
    this share of all matched pairs (a guided pair costs 3-5 unguided ones).
    fill_from: where mapping starts again after a gap is filled: from the largest model
    of the round before ("largest", COLMAP's mapper given it as its input model, so
    only the frames outside it are registered) or from nothing ("scratch"; the whole
    mapping again).
    pairing: which frames are matched: those within `overlap` in video order, or every
    pair (`exhaustive`, for an unordered photo set such as a ring around an object);
    guided_matching: COLMAP's matching again under each pair's two-view geometry.
    denoise_sigma_px / contrast_clip: features are detected on copies of the frames
    smoothed by a Gaussian of this σ and given local contrast (CLAHE on the lightness,
    this clip limit, 8×8 tiles; 0 for neither): on pale, plain walls under render or
    sensor noise, SIFT's difference-of-Gaussian peaks are noise or below its threshold.
    On `tiny` at 4 spp, seeds 7–12, COLMAP's detection registered 20, 7, 11, 20, 20 and
    0 of 20 frames; both together 20 of 20 at every seed (either alone: 2–20). The
    model's colours and every later stage use the frames as they are. peak_threshold:
    SIFT's (COLMAP's 0.0067; 0.002 also registered every seed, but on copper-15mm its
    extra features made matching 18× slower).
    join_window / join_max_ratio / join_min_inliers: where mapping still splits after
    gap filling, the last `join_window` registered frames of each piece, the first of the
    next and every frame between are matched with each other at a looser ratio test
    (COLMAP: 0.8) and a lower inlier count (COLMAP: 15), and mapping runs once more with
    `join_min_inliers` for registration too; the result is kept where its largest model
    holds more frames (0, the default: no joining). On stress-stainless-shake (25 mm,
    0.6 mm of hand shake; `join_window` 10) the pieces of 51 and 23 frames became one of
    103 of 107 and the panorama's coverage rose from 0.52 to 0.96, but the model bends at
    the weak link (ATE 8.0 mm against 1.0 mm on the one piece; that piece's own frames
    2-3 mm off where they were 0.5-1 mm). join_max_bend tells such a join: each piece of
    five frames or more must keep its shape in the joined model, its camera centres
    within this share of their spread of where the best similarity puts them
    (`piece_bends`); a join that bends a piece more is not kept.
    pose_check: in video (sequential pairing) a frame whose pose disagrees with both its
    registered neighbours in the video is taken out of the model and, with the
    incremental mapper, registered again from the rest of it (`pose_outliers`: its centre
    more than pose_check_factor steps from the midpoint of theirs, or its orientation
    turned from both by more than that many times their own turn and at least
    pose_check_min_turn_deg). On stress-duct-bend the mapper's initial pair held a frame
    posed 64 mm and 70° wrong that bundle adjustment never moved (ATE 7.1-8.4 mm, scale
    1.5-21 % off over three runs); registered again alone it fell in line but the model
    stayed bent (ATE 3.2 mm), so where a frame is out of line the mapping is first done
    again beginning from another frame (`check_poses`). Frames still out of line after
    that are left out. The first and last frame are not judged, nor two neighbours
    wrong alike.
    ba_global_ratio: the incremental mapper adjusts the whole model again each time it
    has grown by this factor in frames or points (COLMAP: 1.1).
    ba_global_refinements / ba_local_refinements: how many times a global / local bundle
    adjustment is run again after filtering its outliers (COLMAP: 5 / 2). On
    copper-15mm, mapping alone took 24 s instead of 42 s with 2 / 1 and a ratio of 1.3,
    but the panorama's p95 displacement grew from 0.50 to 0.74 mm
    (docs/videoscope-unwrap.md, Cost), so COLMAP's stay.
    threads: threads of extraction, matching and mapping (-1: every core). With 1 and
    the fixed random seed a run repeats exactly (docs/scoring.md, run-to-run spread);
    with several, the order in which threads finish changes the result a little.
    """

    mapper: Literal["incremental", "global"] = "incremental"
    pairing: Literal["sequential", "exhaustive"] = "sequential"
    overlap: int = Field(10, ge=1)
    guided_matching: bool = False
    max_features: int = Field(4096, ge=64)
    refine_intrinsics: bool = False
    min_matches: int = Field(15, ge=1)
    abs_pose_min_inliers: int = Field(15, ge=3)
    init_forward: float = Field(0.999, gt=0, le=1)
    init_min_angle_deg: float = Field(6.0, gt=0)
    tri_min_angle_deg: float = Field(0.75, gt=0)
    max_reg_trials: int = Field(6, ge=1)
    first_octave: int = Field(-1, ge=-1)
    detect_scale: float = Field(1.0, gt=0.1, le=2.0)
    extractor: Literal["colmap", "opencv"] = "colmap"
    opencv_contrast: float = Field(0.03, gt=0)
    denoise_sigma_px: float = Field(1.0, ge=0)
    contrast_clip: float = Field(2.0, ge=0)
    peak_threshold: float = Field(0.02 / 3, gt=0)  # COLMAP's
    fill_rounds: int = Field(2, ge=0)
    fill_max_frames: int = Field(200, ge=0)
    fill_from: Literal["largest", "scratch"] = "largest"
    guided_fallback: bool = True
    guided_max_share: float = Field(0.5, ge=0, le=1)
    threads: int = Field(-1, ge=-1)
    ba_global_ratio: float = Field(1.1, gt=1)
    ba_global_refinements: int = Field(5, ge=1)
    ba_local_refinements: int = Field(2, ge=1)
    pose_check: bool = True
    pose_check_factor: float = Field(5.0, gt=1)
    pose_check_min_turn_deg: float = Field(10.0, gt=0)
    join_window: int = Field(0, ge=0)
    join_max_ratio: float = Field(0.9, gt=0, le=1)
    join_min_inliers: int = Field(10, ge=3)
    join_max_bend: float = Field(0.02, gt=0)


confs = {"sequential-incremental": Conf()}
confs["sequential-global"] = confs["sequential-incremental"].model_copy(update={"mapper": "global"})
# An unordered photo set (check-real's Temple ring): every pair matched, no video to fill
# gaps from, GLOMAP's global mapper (on Temple 16/16 at 1.85 mm where the incremental one
# gave 2.8 mm, 3.3 mm with guided matching; docs/results-003.md).
# Sharp photos, not noisy video: detected as COLMAP does (no smoothing or contrast), as
# the Temple figures were measured.
confs["exhaustive-photos"] = confs["sequential-incremental"].model_copy(
    update={
        "pairing": "exhaustive",
        "fill_rounds": 0,
        "mapper": "global",
        "denoise_sigma_px": 0.0,
        "contrast_clip": 0.0,
    }
)
# check-real runs a method's SfM step with the photo preset of its video preset
PHOTO_PRESETS = {
    "sequential-incremental": "exhaustive-photos",
    "sequential-global": "exhaustive-photos",
}


def _extract(conf: Conf, db: Path, images: Path, camera: pycolmap.Camera, names: list[str]) -> None:
    """Features of the images (only `names` when given: images added to the database)."""
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera.model.name
    reader.camera_params = ",".join(f"{p:.10g}" for p in camera.params)
    if conf.extractor == "opencv":
        _extract_opencv(conf, db, images, reader, names)
        return
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = held_to(conf.threads)
    extraction.sift.max_num_features = conf.max_features
    extraction.sift.first_octave = conf.first_octave
    extraction.sift.peak_threshold = conf.peak_threshold
    pycolmap.extract_features(
        db,
        images,
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
    )


def opencv_sift(grey: np.ndarray, max_features: int, contrast: float):
    """OpenCV's SIFT (doubled first octave, as COLMAP's default) as COLMAP stores it:
    keypoints (x, y, scale, orientation) with pixel centres at +0.5, and RootSIFT
    descriptors (L1-normalised, square-rooted) as unsigned bytes (× 512), COLMAP's
    L1_ROOT normalisation."""
    import cv2

    sift = cv2.SIFT_create(nfeatures=max_features, contrastThreshold=contrast)
    kps, desc = sift.detectAndCompute(grey, None)
    if desc is None or not len(kps):
        return np.zeros((0, 4), np.float32), np.zeros((0, 128), np.uint8)
    kp = np.array(
        [(k.pt[0] + 0.5, k.pt[1] + 0.5, k.size / 2, np.deg2rad(k.angle)) for k in kps],
        np.float32,
    )
    desc = desc / np.maximum(desc.sum(1, keepdims=True), 1e-12)
    return kp, np.clip(np.round(np.sqrt(desc) * 512), 0, 255).astype(np.uint8)


def _extract_opencv(conf: Conf, db: Path, images: Path, reader, names: list[str]) -> None:
    """OpenCV's SIFT on every core, written into COLMAP's database (images imported
    first, as COLMAP's own extraction does)."""
    import cv2

    pycolmap.Database.open(db).close()  # created, as import_images needs it
    pycolmap.import_images(
        db, images, pycolmap.CameraMode.SINGLE, image_names=names, options=reader
    )
    database = pycolmap.Database.open(db)
    try:
        todo = [
            im for im in database.read_all_images() if not database.exists_keypoints(im.image_id)
        ]

        def detect(im):
            grey = cv2.imread(str(images / im.name), cv2.IMREAD_GRAYSCALE)
            return im.image_id, opencv_sift(grey, conf.max_features, conf.opencv_contrast)

        for image_id, (kp, desc) in ordered_map(detect, todo, conf.threads):
            database.write_keypoints(image_id, kp)
            database.write_descriptors(
                image_id, pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, desc)
            )
    finally:
        database.close()


def detection_size(width: int, height: int, scale: float) -> tuple[int, int]:
    """(width, height) of a frame's detection copy resized by `scale`."""
    return max(1, round(width * scale)), max(1, round(height * scale))


def unscale_features(db: Path, camera: pycolmap.Camera, scale: float) -> None:
    """Features detected on copies resized by `scale` moved back into the frame: each
    camera the extraction made at the copies' size gets the frame's, and the keypoints
    of its images (place and shape; pixel centres at +0.5 as cv2.resize keeps them) are
    divided by the copies' scale in each direction. COLMAP's SIFT stores a keypoint's
    shape as an affine matrix (x, y, a11, a12, a21, a22), `opencv_sift` as a scale and
    an orientation (x, y, scale, angle)."""
    w, h = detection_size(camera.width, camera.height, scale)
    sx, sy = w / camera.width, h / camera.height
    database = pycolmap.Database.open(db)
    try:
        resized = set()
        for cam in database.read_all_cameras():
            if (cam.width, cam.height) == (w, h):
                cam.width, cam.height = camera.width, camera.height
                database.update_camera(cam)
                resized.add(cam.camera_id)
        for im in database.read_all_images():
            if im.camera_id in resized and database.exists_keypoints(im.image_id):
                keypoints = np.array(database.read_keypoints(im.image_id), np.float32)
                if keypoints.shape[1] == 6:
                    keypoints[:, [0, 2, 3]] /= sx  # x and the affine shape's first row
                    keypoints[:, [1, 4, 5]] /= sy
                else:
                    keypoints[:, :3] /= (sx, sy, math.sqrt(sx * sy))
                database.update_keypoints(im.image_id, keypoints)
    finally:
        database.close()


def _match(conf: Conf, db: Path, guided: bool = False) -> None:
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = held_to(conf.threads)
    matching.guided_matching = conf.guided_matching or guided
    if conf.pairing == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=matching)
        return
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = conf.overlap
    pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing)


def _map(
    conf: Conf, db: Path, images: Path, models: Path, start: Path | None = None, first: int = -1
) -> dict:
    """The models mapped from the database; the incremental mapper goes on from the model
    in `start` where one is given, or begins from the image id `first` (and a partner it
    chooses) where that is given."""
    if conf.mapper == "global":
        options = pycolmap.GlobalPipelineOptions()
        options.num_threads = held_to(conf.threads)
        return pycolmap.global_mapping(db, images, models, options)
    options = pycolmap.IncrementalPipelineOptions()
    options.min_num_matches = conf.min_matches
    refine = conf.refine_intrinsics
    options.ba_refine_focal_length = refine
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = refine
    options.mapper.abs_pose_refine_focal_length = refine
    options.mapper.abs_pose_refine_extra_params = refine
    options.mapper.abs_pose_min_num_inliers = conf.abs_pose_min_inliers
    options.mapper.abs_pose_min_inlier_ratio = 0.1
    options.mapper.init_max_forward_motion = conf.init_forward
    options.mapper.init_min_tri_angle = conf.init_min_angle_deg
    options.triangulation.min_angle = conf.tri_min_angle_deg
    options.mapper.filter_min_tri_angle = conf.tri_min_angle_deg
    options.mapper.max_reg_trials = conf.max_reg_trials
    options.ba_global_frames_ratio = options.ba_global_points_ratio = conf.ba_global_ratio
    options.ba_global_max_refinements = conf.ba_global_refinements
    options.ba_local_max_refinements = conf.ba_local_refinements
    options.random_seed = 0  # reproducible runs
    if first >= 0:
        options.init_image_id1 = first
    options.num_threads = held_to(conf.threads)
    return pycolmap.incremental_mapping(
        db, images, models, options=options, input_path="" if start is None else start
    )


def write_start(model: pycolmap.Reconstruction, models_dir: Path) -> Path:
    """`model` written where the next mapping round starts from."""
    start = models_dir / "largest"
    start.mkdir()
    model.write(start)
    return start


def pairs_of_unregistered(db: Path, models: dict) -> tuple[list, int]:
    """The matched pairs (image ids) with a frame in no model, and how many pairs are
    matched in all. (Frames in another model than the largest are a split, which
    `join_pieces` is for.)"""
    inside = {r.images[i].name for r in models.values() for i in r.reg_image_ids()}
    with pycolmap.Database.open(db) as database:
        images = database.read_all_images()
        out = {im.image_id for im in images if im.name not in inside}
        pairs = [
            (a, im.image_id)
            for a in out
            for im in images
            if not (im.image_id in out and im.image_id <= a)  # each pair once
            and database.exists_matches(a, im.image_id)
        ]
        return pairs, database.num_matched_image_pairs()


def forget_pairs(db: Path, pairs: list) -> None:
    """Delete the matches and two-view geometries of `pairs`, so that matching again
    does those pairs only."""
    with pycolmap.Database.open(db) as database:
        for a, b in pairs:
            database.delete_matches(a, b)
            database.delete_two_view_geometry(a, b)


def distinct(models: dict) -> dict:
    """`models` less those whose frames all lie in a larger one: given a model to start
    from, COLMAP's mapper returns it as it was beside a new model where it could not
    extend it and a new one took in its frames again."""
    names = {m: {r.images[i].name for i in r.reg_image_ids()} for m, r in models.items()}
    order = sorted(models, key=lambda m: len(names[m]), reverse=True)
    kept = [m for k, m in enumerate(order) if not any(names[m] <= names[o] for o in order[:k])]
    return {m: models[m] for m in kept}


def registered(model: pycolmap.Reconstruction | None) -> int:
    """Frames registered in `model` (0 for none)."""
    return 0 if model is None else model.num_reg_images()


def gaps(all_names: list[str], model_of: dict[str, int], margin: int = 1) -> list[tuple]:
    """Video-index ranges to fill: around every place where neighbouring extracted frames
    do not lie in one model (a split between models, or frames in none), from `margin`
    extracted frames before it to `margin` after."""
    idx = sorted(frame_index(n) for n in all_names)
    label = [model_of.get(frame_name(k), -1) for k in idx]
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


def join_pairs(pieces: list[list[int]], frames: list[int], window: int) -> list[tuple]:
    """Frame pairs (video indices) to match across each gap between pieces consecutive in
    video order: every pair among the last `window` frames of one piece, the first
    `window` of the next and all frames between."""
    pieces = sorted((sorted(p) for p in pieces if p), key=lambda p: p[0])
    pairs = set()
    for a, b in zip(pieces, pieces[1:], strict=False):
        lo, hi = a[-min(window, len(a))], b[min(window, len(b)) - 1]
        near = [k for k in sorted(frames) if lo <= k <= hi]
        pairs.update((x, y) for i, x in enumerate(near) for y in near[i + 1 :])
    return sorted(pairs)


def join_pieces(conf: Conf, db: Path, images: Path, models: dict, work: Path):
    """Match across the gaps between the models (join_pairs, looser thresholds) and map
    again with looser registration: (the new models, record) — the old ones where the new
    largest model holds no more frames."""
    pieces = [[frame_index(r.images[i].name) for i in r.reg_image_ids()] for r in models.values()]
    frames = [frame_index(n) for n in frame_names(images)]
    pairs = join_pairs(pieces, frames, conf.join_window)
    pairs_file = work / "join_pairs.txt"
    pairs_file.write_text("".join(f"{frame_name(x)} {frame_name(y)}\n" for x, y in pairs))
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = held_to(conf.threads)
    matching.sift.max_ratio = conf.join_max_ratio
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = conf.join_min_inliers
    pairing = pycolmap.ImportedPairingOptions()
    pairing.match_list_path = str(pairs_file)
    pycolmap.match_image_pairs(
        db, matching_options=matching, pairing_options=pairing, verification_options=verification
    )
    looser = conf.model_copy(
        update={"abs_pose_min_inliers": conf.join_min_inliers, "min_matches": conf.join_min_inliers}
    )
    out = work / "models-join"
    out.mkdir()
    joined = _map(looser, db, images, out)
    size = {
        k: max((r.num_reg_images() for r in m.values()), default=0)
        for k, m in (("before", models), ("after", joined))
    }
    best = max(joined.values(), key=lambda r: r.num_reg_images(), default=None)
    bends = (
        []
        if best is None
        else piece_bends([centres_by_name(r) for r in models.values()], centres_by_name(best))
    )
    kept = size["after"] > size["before"] and all(b <= conf.join_max_bend for b in bends)
    record = {
        "pairs": len(pairs),
        "largest_before": size["before"],
        "largest_after": size["after"],
        "piece_bends": bends,
        "kept": kept,
    }
    if size["after"] > size["before"] and not kept:
        log.warning("sfm: the join bends a piece by %.3g of its size; pieces kept", max(bends))
    return (joined if kept else models), record


def centres_by_name(rec: pycolmap.Reconstruction) -> dict[str, np.ndarray]:
    """Camera centres of a model's registered frames, by frame name."""
    return {rec.images[i].name: rec.images[i].projection_center() for i in rec.reg_image_ids()}


def pose_outliers(
    centres: np.ndarray, rotations: np.ndarray, factor: float, min_turn_deg: float
) -> np.ndarray:
    """Indices of the poses (in video order: (N, 3) centres, (N, 3, 3) rotations) that
    disagree with both neighbours: a centre farther from the midpoint of theirs than
    `factor` times the larger of the neighbours' distance and its median over the
    video (so a neighbour of a wrong pose, whose own neighbours lie far apart, is not
    judged by it), or an orientation turned from each neighbour by more than `factor`
    times their turn from each other and at least `min_turn_deg`. The ends are not
    judged."""
    if len(centres) < 3:
        return np.zeros(0, int)
    before, here, after = centres[:-2], centres[1:-1], centres[2:]
    spread = np.linalg.norm(after - before, axis=1)
    off = np.linalg.norm(here - (before + after) / 2, axis=1)
    far = off > factor * np.maximum(spread, np.median(spread))
    r_before, r_here, r_after = rotations[:-2], rotations[1:-1], rotations[2:]
    limit = np.maximum(math.radians(min_turn_deg), factor * rotation_angles(r_before, r_after))
    turned = (rotation_angles(r_here, r_before) > limit) & (
        rotation_angles(r_here, r_after) > limit
    )
    return np.flatnonzero(far | turned) + 1


def out_of_line(conf: Conf, model: pycolmap.Reconstruction) -> list[str]:
    """The names of `model`'s frames whose poses `pose_outliers` finds."""
    images = registered_images(model)  # video order
    rotations = np.array([im.cam_from_world().rotation.matrix() for im in images])
    found = pose_outliers(
        camera_centres(model), rotations, conf.pose_check_factor, conf.pose_check_min_turn_deg
    )
    return [images[k].name for k in found]


def take_out(model: pycolmap.Reconstruction, names: list[str]) -> None:
    """Deregister the frames `names` from `model` (their observations go with them)."""
    for i in list(model.reg_image_ids()):
        if model.images[i].name in names:
            model.deregister_frame(model.images[i].frame_id)


def _new_dir(path: Path) -> Path:
    path.mkdir()
    return path


def far_and_connected(model: pycolmap.Reconstruction, avoid: list[str]) -> int:
    """Where mapping begins again: the image id of the frame with the most triangulated
    points in `model` of those at least half as far (in video order) from every frame
    named in `avoid` as the farthest is. (Near them the pairs that went wrong would be
    chosen again: beginning from the best-connected frame next to the wrong one on
    stress-duct-bend gave the same model.)"""
    images = registered_images(model)  # video order
    bad = np.array([k for k, im in enumerate(images) if im.name in avoid])
    away = np.abs(np.arange(len(images))[:, None] - bad[None]).min(1)
    keep = [im for k, im in enumerate(images) if away[k] >= away.max() / 2]
    return max(keep, key=lambda im: im.num_points3D).image_id


def check_poses(conf: Conf, db: Path, images: Path, work: Path, models: dict, best):
    """`models` and the largest after the pose check, with what was done for sfm.json.
    Where frames are out of line, the incremental mapper maps again from scratch,
    beginning far from them (`far_and_connected`: a wrong initial pair bends the whole
    model), kept where it registers as many frames with fewer out of line; the
    frames still out of line are taken out and registered again from the rest, and
    those out of line after that are left out."""
    found = out_of_line(conf, best)
    record = {
        "out_of_line": found,
        "mapped_again_from": None,
        "registered_again": [],
        "left_out": [],
    }
    if not found:
        return models, best, record
    log.info("sfm: %d frame(s) out of line with their neighbours: %s", len(found), found)
    if conf.mapper == "incremental":
        first = far_and_connected(best, found)
        again = distinct(_map(conf, db, images, _new_dir(work / "models-posecheck"), first=first))
        best_again = max(again.values(), key=lambda r: r.num_reg_images(), default=None)
        found_again = out_of_line(conf, best_again) if best_again else found
        if registered(best_again) >= registered(best) and len(found_again) < len(found):
            record["mapped_again_from"] = best.images[first].name
            models, best, found = again, best_again, found_again
            log.info(
                "sfm: mapped again from %s: %d out of line", record["mapped_again_from"], len(found)
            )
    if not found:
        return models, best, record
    take_out(best, found)
    if conf.mapper == "incremental":
        models_dir = _new_dir(work / "models-reregister")
        grown = distinct(_map(conf, db, images, models_dir, write_start(best, models_dir)))
        if grown:
            models = grown
            best = max(models.values(), key=lambda r: r.num_reg_images())
    still = out_of_line(conf, best)
    take_out(best, still)
    inside = {best.images[i].name for i in best.reg_image_ids()}
    record["registered_again"] = [n for n in found if n in inside]
    record["left_out"] = [n for n in found if n not in inside] + [
        n for n in still if n not in found
    ]
    return models, best, record


def piece_bends(
    pieces: list[dict[str, np.ndarray]], joined: dict[str, np.ndarray], min_frames: int = 5
) -> list[float]:
    """How much a join bent each piece (camera centres by name): the RMS distance of the
    piece's centres, moved by the similarity that best puts them onto the same frames in
    the joined model, from those, over their RMS spread there (0: the piece kept its
    shape). Pieces with fewer than `min_frames` frames in both are left out; a piece
    whose similarity cannot be estimated counts as bent (inf)."""
    out = []
    for piece in pieces:
        names = [n for n in piece if n in joined]
        if len(names) < min_frames:
            continue
        src = np.array([piece[n] for n in names])
        dst = np.array([joined[n] for n in names])
        sim = pycolmap.estimate_sim3d(src, dst)
        spread = float(np.sqrt(((dst - dst.mean(0)) ** 2).sum(1).mean()))
        if sim is None or spread <= 0:
            out.append(float("inf"))
            continue
        m = sim.matrix()
        moved = src @ m[:, :3].T + m[:, 3]
        out.append(float(np.sqrt(((moved - dst) ** 2).sum(1).mean()) / spread))
    return out


def model_pieces(models, all_names: list[str]) -> list[dict]:
    """Each model's frames, first and last frame, and the share of the video span (from
    the first extracted frame to the last) those two enclose; the largest first."""
    idx = [frame_index(n) for n in all_names]
    span = max(idx) - min(idx) + 1 if idx else 1
    pieces = []
    for r in models:
        k = sorted(frame_index(r.images[i].name) for i in r.reg_image_ids())
        if k:
            share = (k[-1] - k[0] + 1) / span
            pieces.append({"frames": len(k), "first": k[0], "last": k[-1], "video_share": share})
    return sorted(pieces, key=lambda p: -p["frames"])


def detection_image(image: np.ndarray, sigma_px: float, clip: float) -> np.ndarray:
    """A frame prepared for feature detection: Gaussian-smoothed (σ px; 0: not) and given
    local contrast by CLAHE on its lightness (clip limit; 0: not)."""
    import cv2

    out = np.ascontiguousarray(image[..., :3])
    if sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), sigma_px)
    if clip > 0:
        lab = cv2.cvtColor(out, cv2.COLOR_RGB2LAB)
        lab[..., 0] = cv2.createCLAHE(clipLimit=clip, tileGridSize=(8, 8)).apply(lab[..., 0])
        out = cv2.cvtColor(lab, cv2.COLOR_LAB2RGB)
    return out


def prepare_detection(conf: Conf, images: Path, detect: Path, names: list[str]) -> None:
    """detection_image of each named frame (every frame when none are named) in `detect`,
    grey as SIFT sees it (a third of the PNG to write and for COLMAP to read), resized
    by `detect_scale`."""
    import cv2

    detect.mkdir(exist_ok=True)

    def prepare(name: str) -> None:
        image = detection_image(read_png(images / name), conf.denoise_sigma_px, conf.contrast_clip)
        grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        if conf.detect_scale != 1:
            size = detection_size(grey.shape[1], grey.shape[0], conf.detect_scale)
            grey = cv2.resize(
                grey,
                size,
                interpolation=cv2.INTER_AREA if conf.detect_scale < 1 else cv2.INTER_CUBIC,
            )
        write_png(detect / name, grey)

    for _ in ordered_map(prepare, names or frame_names(images), conf.threads):
        pass


def fill_gaps(video: Path, images: Path, ranges: list[tuple[int, int]], limit: int) -> list[str]:
    """Write every video frame inside the ranges that is not there yet; their names."""
    wanted = {k for lo, hi in ranges for k in range(lo, hi + 1)}
    wanted = set(sorted(k for k in wanted if not (images / frame_name(k)).exists())[:limit])
    if not wanted:
        return []
    added = []
    for k, _, image in read_frames(video, only=wanted):
        write_png(images / frame_name(k), image)
        added.append(frame_name(k))
        if k >= max(wanted):
            break
    return added


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    """Reconstruct the frames; the largest model (no scale yet) goes to `sfm/model`.

    Where mapping leaves frames out (the model splits, or frames fail to register), the
    video frames between the registered ones around each gap are added, matched and
    mapping runs again (`fill_rounds` times at most), from the largest model so far
    (`fill_from`): denser frames where the scene is hard, as 000 and 001 advise for
    shaky footage. Where frames stay out and there is no video frame left to add, their
    pairs are matched again, guided, and mapping goes on once more (`guided_fallback`).
    """
    out_dir = Path(out_dir)
    camera = read_camera(inputs["camera"])
    work = out_dir / RUN.sfm
    shutil.rmtree(work, ignore_errors=True)
    images = work / "images"
    link_frames(inputs["frames"], images)
    n_frames = len(frame_names(images))
    if n_frames < 2:
        raise InputError(f"{inputs['frames']}: {n_frames} frame(s); SfM needs at least 2")
    db = work / "database.db"
    timings: dict[str, float] = {"extract": 0.0, "match": 0.0, "map": 0.0}
    filled: list[str] = []
    new_names: list[str] = []
    fallback = None
    guided_pairs = 0
    start: Path | None = None
    unguided = None  # (models, best) before the guided fallback, once it is tried
    for round_ in range(conf.fill_rounds + 1):
        if round_ == 0 or new_names:
            with timed(timings, "extract", add=True):
                prepare_detection(conf, images, work / "detect", new_names)
                _extract(conf, db, work / "detect", camera, new_names)
                if conf.detect_scale != 1:
                    unscale_features(db, camera, conf.detect_scale)
        with timed(timings, "match", add=True):
            _match(conf, db, guided=unguided is not None)
        models_dir = work / f"models-{round_}"
        models_dir.mkdir()
        with timed(timings, "map", add=True):
            models = distinct(_map(conf, db, images, models_dir, start))
        best = max(models.values(), key=lambda r: r.num_reg_images(), default=None)
        if unguided is not None:
            fallback = "kept" if registered(best) > registered(unguided[1]) else "not kept"
            log.info("sfm: guided matching: %d frames registered, %s", registered(best), fallback)
            if fallback == "not kept":
                models, best = unguided
            break
        model_of = {r.images[i].name: m for m, r in models.items() for i in r.reg_image_ids()}
        todo = gaps(frame_names(images), model_of) if best else []
        if not todo or round_ == conf.fill_rounds:
            break
        new_names = fill_gaps(inputs["video"], images, todo, conf.fill_max_frames)
        if not new_names:
            if not conf.guided_fallback or conf.guided_matching:
                break
            pairs, n_pairs = pairs_of_unregistered(db, models)
            guided_pairs = len(pairs)
            left_out = len(frame_names(images)) - registered(best)
            if not pairs or guided_pairs > conf.guided_max_share * n_pairs:
                fallback = f"not tried: {guided_pairs} of {n_pairs} pairs with a frame in no model"
                log.info(
                    "sfm: %d frames left out; guided matching not tried (%s)", left_out, fallback
                )
                break
            log.info(
                "sfm: %d frames left out, none to add: their %d pairs matched again, guided",
                left_out,
                guided_pairs,
            )
            unguided = (models, best)
            forget_pairs(db, pairs)
            start = write_start(best, models_dir)
            continue
        filled += new_names
        if conf.fill_from == "largest" and conf.mapper == "incremental":
            start = write_start(best, models_dir)
        log.info(
            "sfm: %d models %s; adding %d video frames in %d gap(s)",
            len(models),
            sorted((r.num_reg_images() for r in models.values()), reverse=True),
            len(new_names),
            len(todo),
        )
    pose_check = None
    if best is not None and conf.pose_check and conf.pairing == "sequential":
        with timed(timings, "pose_check"):
            models, best, pose_check = check_poses(conf, db, images, work, models, best)
    join = None
    if len(models) > 1 and conf.join_window > 0:
        with timed(timings, "join"):
            models, join = join_pieces(conf, db, images, models, work)
        best = max(models.values(), key=lambda r: r.num_reg_images(), default=None)
        log.info("sfm: joining pieces: largest model %(largest_before)d → %(largest_after)d", join)
    n_frames = len(frame_names(images))
    sizes = sorted((r.num_reg_images() for r in models.values()), reverse=True)
    info = {
        "join": join,
        "frames": n_frames,
        "models": sizes,
        "pieces": model_pieces(models.values(), frame_names(images)),
        "filled_frames": filled,
        "fill_from": conf.fill_from if conf.mapper == "incremental" else "scratch",
        "guided_fallback": fallback,  # None where not tried
        "guided_pairs": guided_pairs,
        "pose_check": pose_check,  # None where not made
        "timings_s": timings,
        "mapper": conf.mapper,
        "threads": held_to(conf.threads),  # -1: every core
    }
    model_dir = work / "model"
    model_dir.mkdir()
    if best is None:
        info.update(registered=[], registered_fraction=0.0)
        write_json(out_dir / RUN.sfm_record, info)
        log.warning("sfm: no model could be built from %d frames", n_frames)
        return model_dir
    if len(sizes) > 1:
        log.warning("sfm: mapping split into %d models %s; keeping the largest", len(sizes), sizes)
    best.write(model_dir)
    names = sorted(best.images[i].name for i in best.reg_image_ids())
    info.update(
        registered=names, registered_fraction=len(names) / n_frames, points=best.num_points3D()
    )
    write_json(out_dir / RUN.sfm_record, info)
    log.info(
        "sfm: %d of %d frames registered, %d points", len(names), n_frames, best.num_points3D()
    )
    return model_dir
