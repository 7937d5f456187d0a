"""Stage: classic structure from motion with OpenCV and NumPy (003), not pycolmap's mapper.

The frames are turned into pinhole views (fisheye frames through `cv2.fisheye`
undistortion maps, a pinhole of `fisheye_fov_deg` horizontal field of view and the
frame's size; the rest of the image circle is cropped), then `pipeline.opencv_sfm` does
the work: SIFT, FLANN k-d tree k = 2 with Lowe's ratio, RANSAC fundamental matrix,
`findEssentialMat` + `recoverPose` for the initial pair, PnP RANSAC for further frames,
`triangulatePoints`, and a SciPy bundle adjustment unless `bundle` is off (003 as it
was). The model is written as the pycolmap stage writes its own: a COLMAP model in
`sfm/model` with the ORIGINAL camera (keypoints mapped back to its pixels) and frames
named as frames, `sfm/images` (the frames, linked) and `sfm.json`, so scale, fit, unwrap
and the bench read it unchanged.
"""

from __future__ import annotations

import itertools
import logging
import shutil
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pycolmap
from pydantic import Field

from formats.errors import InputError
from formats.files import read_json_object, write_json
from formats.layout import RUN
from formats.names import frame_names
from formats.observed import read_camera

from . import opencv_sfm as cv_sfm
from .colmap_model import link_frames
from .stabilisation import apply_warp
from .stage import Produced, StageConf, timed

log = logging.getLogger(__name__)

NAME = "classic_sfm"
INPUTS = {
    "frames": Produced(RUN.frames),
    "mask": Produced(RUN.frames_mask, optional=True),
    "camera": Produced(RUN.camera),
    "stabilised": Produced(RUN.stabilised, optional=True),
    "stabilisation": Produced(RUN.stabilisation, optional=True),
}
OUTPUTS = (f"{RUN.sfm}/model", f"{RUN.sfm}/images", RUN.sfm_record)


class Conf(StageConf):
    """ratio: Lowe's ratio (003: 0.65); pairs: frames within `overlap` of each other in
    video order, or all pairs (`exhaustive`, for unordered photo sets); contrast_threshold:
    SIFT's (OpenCV's default 0.04 finds few features on plain walls); fisheye_fov_deg:
    the horizontal field of view kept of a fisheye frame; guided_px: once a pair's RANSAC
    F is found, its matches are searched again within this distance of the epipolar lines
    at the same ratio (`opencv_sfm.guided_matches`; None: off, 003's matching as it was) —
    on Temple's sparse ring it is what gives enough three-view tracks to link every view;
    pose_guided_deg / pose_guided_px: matching again under the estimated poses before the
    final adjustment (see `opencv_sfm.SfmOptions`); stabilised_warps: where the
    stabilise stage warped the frames, `undo` maps the keypoints found in the warped
    frames back to the original ones (the model belongs to the camera of camera.json),
    `ignore` takes the warped frames as camera images (003 with VidStab's output).
    The rest: see `opencv_sfm.SfmOptions`."""

    max_features: int = Field(8000, ge=64)
    contrast_threshold: float = Field(0.01, gt=0)
    ratio: float = Field(0.65, gt=0, lt=1)
    pairs: Literal["sequential", "exhaustive"] = "sequential"
    overlap: int = Field(10, ge=1)
    fundamental_px: float = Field(1.0, gt=0)
    guided_px: float | None = Field(2.0, gt=0)
    pose_guided_deg: float | None = Field(50.0, gt=0, le=180)
    pose_guided_px: float = Field(2.0, gt=0)
    min_pair_inliers: int = Field(20, ge=8)
    init_min_angle_deg: float = Field(3.0, gt=0)
    pnp_px: float = Field(2.0, gt=0)
    min_pnp_inliers: int = Field(12, ge=6)
    tri_px: float = Field(2.0, gt=0)
    tri_min_angle_deg: float = Field(1.0, gt=0)
    bundle: bool = True
    ba_growth: float = Field(1.2, ge=1.0)
    ba_max_evaluations: int = Field(30, ge=1)
    ba_final_evaluations: int = Field(100, ge=1)
    huber_px: float = Field(1.0, gt=0)
    relative_fallback: bool = True
    min_scale_points: int = Field(3, ge=2)
    fisheye_fov_deg: float = Field(120.0, gt=10, lt=170)
    stabilised_warps: Literal["undo", "ignore"] = "undo"

    def options(self) -> cv_sfm.SfmOptions:
        keys = cv_sfm.SfmOptions.__dataclass_fields__
        return cv_sfm.SfmOptions(**{k: v for k, v in self.model_dump().items() if k in keys})


confs = {"bundle-adjusted": Conf()}
confs["no-ba"] = confs["bundle-adjusted"].model_copy(update={"bundle": False})
# An unordered photo set (check-real's Temple ring): every pair matched.
for _name in ("bundle-adjusted", "no-ba"):
    confs[f"{_name}-photos"] = confs[_name].model_copy(update={"pairs": "exhaustive"})
# check-real runs a method's SfM step with the photo preset of its video preset
PHOTO_PRESETS = {"bundle-adjusted": "bundle-adjusted-photos", "no-ba": "no-ba-photos"}


class PinholeView:
    """How a frame of the camera becomes the pinhole view the OpenCV steps see, and back.

    OpenCV puts the centre of the top-left pixel at (0, 0), COLMAP at (0.5, 0.5)."""

    def __init__(self, camera: pycolmap.Camera, fov_deg: float):
        self.camera = camera
        model = camera.model.name
        p = np.asarray(camera.params, float)
        size = (camera.width, camera.height)
        self.maps = None
        if model == "PINHOLE":
            self.K = np.array([[p[0], 0, p[2] - 0.5], [0, p[1], p[3] - 0.5], [0, 0, 1]])
        elif model == "SIMPLE_PINHOLE":
            self.K = np.array([[p[0], 0, p[1] - 0.5], [0, p[0], p[2] - 0.5], [0, 0, 1]])
        elif model == "OPENCV_FISHEYE":
            Kf = np.array([[p[0], 0, p[2] - 0.5], [0, p[1], p[3] - 0.5], [0, 0, 1]])
            m1, m2, self.K = cv_sfm.fisheye_pinhole_maps(Kf, p[4:8], size, fov_deg)
            self.maps = (m1, m2)
        elif model == "OPENCV":
            Ko = np.array([[p[0], 0, p[2] - 0.5], [0, p[1], p[3] - 0.5], [0, 0, 1]])
            self.maps = cv2.initUndistortRectifyMap(Ko, p[4:8], np.eye(3), Ko, size, cv2.CV_32FC1)
            self.K = Ko
        else:
            raise InputError(
                f"camera model {model}: the classic method takes PINHOLE, SIMPLE_PINHOLE, "
                "OPENCV or OPENCV_FISHEYE frames"
            )

    def image(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        if self.maps is None:
            return image
        interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(image, *self.maps, interp, borderMode=cv2.BORDER_CONSTANT)

    def to_view_pixels(self, uv: np.ndarray) -> np.ndarray:
        """COLMAP pixels of the original camera → pixels of the pinhole view."""
        norm = np.asarray(self.camera.cam_from_img(np.asarray(uv, float)), float)[:, :2]
        return norm * self.K[[0, 1], [0, 1]] + self.K[:2, 2]

    def to_camera_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Pixels of the pinhole view → COLMAP pixels of the original camera (pycolmap
        projects, being the reference)."""
        norm = (xy - self.K[:2, 2]) / self.K[[0, 1], [0, 1]]
        return self.camera.img_from_cam(np.c_[norm, np.ones(len(norm))], check_cheirality=False)


def pairs_to_match(n: int, conf: Conf) -> list[tuple[int, int]]:
    if conf.pairs == "exhaustive":
        return list(itertools.combinations(range(n), 2))
    return [(i, j) for i in range(n) for j in range(i + 1, min(n, i + 1 + conf.overlap))]


def build_model(
    camera: pycolmap.Camera,
    names: list[str],
    keypoints: list[np.ndarray],
    colours: list[np.ndarray],
    result: cv_sfm.SfmResult,
) -> pycolmap.Reconstruction:
    """The COLMAP model: the original camera, one image per registered frame (all its
    keypoints, in the camera's pixels), the points with their tracks and colours."""
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera(
        model=camera.model.name,
        width=camera.width,
        height=camera.height,
        params=camera.params,
        camera_id=1,
    )
    rec.add_camera_with_trivial_rig(cam)
    for k in sorted(result.poses):
        R, t = result.poses[k]
        image = pycolmap.Image(name=names[k], keypoints=keypoints[k], camera_id=1, image_id=k + 1)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(np.c_[R, t]))
    for xyz, elems in zip(result.points, result.point_tracks, strict=True):
        if len(elems) < 2:
            continue
        track = pycolmap.Track()
        for im, kp in elems:
            track.add_element(int(im) + 1, int(kp))
        colour = np.mean([colours[im][kp] for im, kp in elems], axis=0).astype(np.uint8)
        rec.add_point3D(xyz, track, colour)
    return rec


def read_warps(path: Path | None) -> dict[str, np.ndarray] | None:
    """Each frame's stabilising warp (stabilise stage), None where none was applied."""
    if path is None:
        return None
    record = read_json_object(path, "the stabilise stage's record {enabled, warps}")
    if not record.get("enabled"):
        return None
    return {name: np.asarray(w, float) for name, w in record["warps"].items()}


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    """Reconstruct the frames; the model (no scale) goes to `sfm/model`."""
    out_dir = Path(out_dir)
    camera = read_camera(inputs["camera"])
    view = PinholeView(camera, conf.fisheye_fov_deg)
    work = out_dir / RUN.sfm
    shutil.rmtree(work, ignore_errors=True)
    images = work / "images"
    warps = read_warps(inputs.get("stabilisation"))
    detect_in = Path(inputs["frames"])
    if warps is not None:
        detect_in = Path(inputs["stabilised"])
    # The model's images: the original frames where the warps are undone, else what SfM saw.
    undo = warps is not None and conf.stabilised_warps == "undo"
    link_frames(Path(inputs["frames"]) if warps is None or undo else detect_in, images)
    names = frame_names(images)
    if len(names) < 2:
        raise InputError(f"{inputs['frames']}: {len(names)} frame(s); SfM needs at least 2")
    lit = None
    if inputs.get("mask") is not None:
        lit = cv2.imread(str(inputs["mask"]), cv2.IMREAD_GRAYSCALE)
    mask = None if lit is None else view.image(lit, nearest=True)
    timings: dict[str, float] = {}
    features, keypoints, colours = [], [], []
    with timed(timings, "extract"):
        for name in names:
            if warps is not None and lit is not None:  # the lit area, warped as the frame
                warped = cv2.warpAffine(lit, warps[name][:2], (camera.width, camera.height))
                mask = view.image(warped, nearest=True)
            bgr = cv2.imread(str(detect_in / name), cv2.IMREAD_COLOR)
            if bgr is None:
                raise InputError(f"{images / name}: not an image OpenCV can read")
            if bgr.shape[:2] != (camera.height, camera.width):
                raise InputError(
                    f"{images / name}: {bgr.shape[1]}x{bgr.shape[0]} pixels, the camera is "
                    f"{camera.width}x{camera.height}"
                )
            pin = view.image(bgr)
            f = cv_sfm.detect_sift(
                cv2.cvtColor(pin, cv2.COLOR_BGR2GRAY),
                conf.max_features,
                conf.contrast_threshold,
                mask,
            )
            uv = view.to_camera_pixels(f.xy)
            if undo:  # back through the warp, in OpenCV's pixel convention
                uv = apply_warp(uv - 0.5, np.linalg.inv(warps[name])) + 0.5
                f = cv_sfm.Features(view.to_view_pixels(uv).astype(f.xy.dtype), f.desc)
            features.append(f)
            keypoints.append(uv)
            ij = np.clip(np.round(f.xy).astype(int), 0, [pin.shape[1] - 1, pin.shape[0] - 1])
            colours.append(pin[ij[:, 1], ij[:, 0], ::-1])
    with timed(timings, "match"):
        verified = cv_sfm.verify_pairs(
            features,
            pairs_to_match(len(names), conf),
            conf.ratio,
            conf.fundamental_px,
            conf.min_pair_inliers,
            conf.guided_px,
        )
    with timed(timings, "map"):
        result = cv_sfm.incremental_sfm(features, verified, view.K, conf.options())
    rec = build_model(camera, names, keypoints, colours, result)
    model_dir = work / "model"
    model_dir.mkdir()
    rec.write(str(model_dir))
    registered = sorted(names[k] for k in result.poses)
    stats = result.stats
    info = {
        "frames": len(names),
        "models": [len(registered)] if registered else [],
        "filled_frames": [],
        "timings_s": timings,
        "mapper": "classic-opencv" + ("" if conf.bundle else "-no-ba"),
        "registered": registered,
        "registered_fraction": len(registered) / len(names),
        "points": rec.num_points3D(),
        "initial_pair": [names[k] for k in result.initial_pair] if result.initial_pair else None,
        "registered_by_pair": [
            [names[k], names[j], n] for k, j, n in stats.get("registered_by_pair", [])
        ],
        "verified_pairs": stats.get("pairs"),
        "reprojection_rms_px": stats.get("reprojection_rms_px"),
        "bundle_adjustments": len(stats.get("bundle", [])),
        "stabilised": None if warps is None else conf.stabilised_warps,
        "pinhole_view": {"K": view.K.tolist(), "fisheye_fov_deg": conf.fisheye_fov_deg}
        if camera.model.name == "OPENCV_FISHEYE"
        else None,
    }
    write_json(out_dir / RUN.sfm_record, info)
    log.info(
        "classic_sfm: %d of %d frames registered, %d points",
        len(registered),
        len(names),
        rec.num_points3D(),
    )
    return model_dir
