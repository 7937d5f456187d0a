"""Stage: the camera the later stages use: the nominal one, or calibrated from a
checkerboard clip (issue 12).

The nominal camera (`observed/camera.json`, a datasheet or an old calibration) may be off
the true one. An inspector films a printed checkerboard before going into the pipe; the
clip is `observed/calibration/checkerboard/` (`video.mp4` and `board.json`,
formats.board). With `source = "checkerboard"` (or `auto`, the default, where the
dataset has the clip) this stage finds the board's inner
corners in every `stride`-th frame and calibrates the intrinsics of the nominal camera's
COLMAP model from them:

- PINHOLE (fx, fy, cx, cy): cv2.calibrateCamera with the distortion fixed at zero, no
  tangential terms and no skew (OpenCV's pinhole has none);
- OPENCV_FISHEYE (fx, fy, cx, cy, k1..k4): cv2.fisheye.calibrate from the nominal camera
  as the intrinsic guess, extrinsics recomputed, no skew; a frame that makes the problem
  ill-conditioned (CALIB_CHECK_COND) is dropped and named in calibration.json. How many
  of k1..k4 are free (the rest zero) is conf `distortion_terms`; `auto` (the default)
  cross-validates 0..4 free terms over folds of the views and keeps the fewest within 5 %
  of the best held-out RMS. Boards rarely reach a fisheye's rim, and free terms the
  corners do not pin bend the model there (30 px at the rim of an 85° circle seen to 50°
  in the tests; 1.96 px on copper-15mm's clip);
- EQUIRECTANGULAR: refused (a 360° camera is not calibrated from one board).

Either way it writes `camera.json` (same model and size as the nominal one; the one every
later stage reads) and `calibration.json` (source, model, reprojection RMS, the frames
tried, the frames used, per-frame RMS, the board). Corner positions are in COLMAP's
pixel convention (the image's top-left corner is (0, 0), a pixel's centre at +0.5), so
the calibrated principal point is COLMAP's: OpenCV's detections are shifted by half a
pixel.

Corner detector (conf `detector`): `sb-subpix` (the default: cv2.findChessboardCornersSB
with its accuracy flag, then cv2.cornerSubPix), `sb` (findChessboardCornersSB alone) or
`classic` (cv2.findChessboardCorners + cornerSubPix). The SB detector is tried without
CALIB_CB_NORMALIZE_IMAGE first: equalising a small lit board on a dark background loses
it. On the H.264 clip of a homography-warped board in tests/pipeline/test_calibrate.py,
`sb` alone gave 0.071 px reprojection RMS and a worst displacement of 0.82 px,
`sb-subpix` 0.053 px and 0.11 px; on copper-15mm's rendered clip 0.065 / 0.30 px against
0.092 / 0.16 px (docs/results-003.md).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from formats.board import BOARD, CLIP, Board, read_board
from formats.errors import InputError
from formats.files import read_json_object, write_json
from formats.layout import DATASET, RUN
from formats.observed import camera_from_json, write_camera
from formats.threads import ordered_map

from .stage import Observed, RunFailed, StageConf

log = logging.getLogger(__name__)

NAME = "calibrate"
CLIP_DIR = f"{DATASET.calibration}/{CLIP}"
INPUTS = {
    "nominal": Observed(DATASET.camera),
    "clip": Observed(CLIP_DIR, optional=True),
}
OUTPUTS = (RUN.camera, RUN.calibration)

MODELS = ("PINHOLE", "OPENCV_FISHEYE")
DETECTORS = ("sb", "sb-subpix", "classic")
DETECTOR = "sb-subpix"


class Conf(StageConf):
    """source: the nominal camera as given, calibrated from the checkerboard clip, or
    `auto` (the clip where the dataset has one, else the nominal camera);
    stride: every stride-th clip frame is searched for the board; detector: `sb`
    (findChessboardCornersSB, accuracy flag) or `classic` (findChessboardCorners +
    cornerSubPix); min_frames: fewest frames with the board to calibrate from;
    distortion_terms: how many of a fisheye's k1..k4 are free (the rest zero), or `auto`
    (the fewest whose cross-validated RMS over `folds` folds of views is within
    SELECT_SLACK of the best)."""

    source: Literal["auto", "nominal", "checkerboard"] = "auto"
    stride: int = Field(1, ge=1)
    detector: Literal["sb", "sb-subpix", "classic"] = DETECTOR
    min_frames: int = Field(8, ge=3)
    max_iterations: int = Field(100, ge=1)
    distortion_terms: Literal["auto", 0, 1, 2, 3, 4] = "auto"
    folds: int = Field(5, ge=2)


confs = {
    "auto": Conf(),
    "nominal": Conf(source="nominal"),
    "checkerboard": Conf(source="checkerboard"),
}


# --------------------------------------------------------------------------- detection


def refine_corners(gray: np.ndarray, corners: np.ndarray, board: Board) -> np.ndarray:
    """cv2.cornerSubPix on (N, 1, 2) OpenCV corners, its window under half a square."""
    import cv2

    grid = corners.reshape(board.rows, board.columns, 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
        np.linalg.norm(np.diff(grid, axis=1), axis=-1).min(),
    )
    # The half-window under half a square: it never reaches a neighbouring corner.
    win = int(np.clip(0.4 * spacing, 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, corners.astype(np.float32), (win, win), (-1, -1), criteria)


def find_corners(gray: np.ndarray, board: Board, detector: str = DETECTOR) -> np.ndarray | None:
    """The board's inner corners in a grey uint8 image, (rows * columns, 2) in COLMAP
    pixel coordinates and OpenCV's row-major order, or None where it is not found.
    detector: `sb` (findChessboardCornersSB, accuracy flag), `sb-subpix` (the same,
    refined by cornerSubPix) or `classic` (findChessboardCorners + cornerSubPix)."""
    import cv2

    size = (board.columns, board.rows)
    if detector in ("sb", "sb-subpix"):
        # Not CALIB_CB_NORMALIZE_IMAGE first: its histogram equalisation of a small lit
        # board on a black background (a probe's LEDs in a dark room) loses the board.
        found, corners = False, None
        for extra in (cv2.CALIB_CB_EXHAUSTIVE, cv2.CALIB_CB_NORMALIZE_IMAGE):
            flags = cv2.CALIB_CB_ACCURACY | extra
            found, corners = cv2.findChessboardCornersSB(gray, size, flags=flags)
            if found:
                break
    elif detector == "classic":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, size, flags=flags)
    else:
        raise ValueError(f"unknown corner detector {detector!r}")
    if not found or corners is None:
        return None
    if detector != "sb":
        corners = refine_corners(gray, corners, board)
    return corners.reshape(-1, 2).astype(np.float64) + 0.5  # OpenCV → COLMAP pixels


# --------------------------------------------------------------------------- calibration


@dataclass
class Calibration:
    """Intrinsics found from board views, in COLMAP's parameter order and pixels."""

    params: list[float]
    rms_px: float
    per_frame_rms_px: list[float]  # one per view used, in the order given
    used: list[int]  # indices into the views given
    dropped: list[dict] = field(default_factory=list)  # {"view", "reason"}
    terms: int | None = None  # a fisheye's free distortion terms
    held_out_rms_px: dict[int, float] | None = None  # by free terms, where selected


def _rms(residuals: list[np.ndarray]) -> tuple[float, list[float]]:
    per = [float(np.sqrt(np.mean(np.sum(r**2, axis=-1)))) for r in residuals]
    every = np.concatenate(residuals)
    return float(np.sqrt(np.mean(np.sum(every**2, axis=-1)))), per


def _criteria(iterations: int):
    import cv2

    return (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, iterations, 1e-12)


def intrinsic_matrix(params) -> np.ndarray:
    """K (3 × 3) of COLMAP's fx, fy, cx, cy (the first four params)."""
    fx, fy, cx, cy = params[:4]
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], np.float64)


def fisheye_kd(params, terms: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """cv2.fisheye's K and D (4 × 1) of OPENCV_FISHEYE params; k beyond `terms` zero."""
    k = list(params[4:8])
    return intrinsic_matrix(params), np.array(
        [*k[:terms], *[0.0] * (4 - terms)], np.float64
    ).reshape(4, 1)


def calibrate_pinhole(
    object_points: np.ndarray,
    views: list[np.ndarray],
    size: tuple[int, int],
    guess: list[float],
    iterations: int = 100,
) -> Calibration:
    """PINHOLE (fx, fy, cx, cy) from board views: cv2.calibrateCamera with distortion
    fixed at zero and no tangential terms, started from `guess`. `size` is (w, h)."""
    import cv2

    K = intrinsic_matrix(guess)
    dist = np.zeros(5)
    flags = (
        cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K1
        | cv2.CALIB_FIX_K2
        | cv2.CALIB_FIX_K3
    )
    obj = [object_points.astype(np.float32) for _ in views]
    img = [v.astype(np.float32) for v in views]
    _, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj, img, size, K, dist, flags=flags, criteria=_criteria(iterations)
    )
    residuals = [
        cv2.projectPoints(object_points, r, t, K, np.zeros(5))[0].reshape(-1, 2) - v
        for r, t, v in zip(rvecs, tvecs, views, strict=True)
    ]
    rms, per = _rms(residuals)
    params = [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])]
    return Calibration(params, rms, per, list(range(len(views))))


ILL_CONDITIONED = re.compile(r"input array (\d+)")
FIX_TERMS = ("CALIB_FIX_K1", "CALIB_FIX_K2", "CALIB_FIX_K3", "CALIB_FIX_K4")
# `auto` keeps the fewest free terms whose held-out RMS is within 5 % (and 0.005 px) of
# the best: more terms fit the corners' part of the image as well but bend the model
# where no corner was seen (all four free left 1.96 px at the rim of copper-15mm's clip,
# two 0.2 px; docs/results-003.md).
SELECT_SLACK = (1.05, 0.005)


def _fisheye_fit(obj, views, keep, size, guess, terms, iterations):
    """One cv2.fisheye.calibrate of the views `keep`, k_{terms+1}..k4 fixed at zero."""
    import cv2

    flags = (
        cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
        | cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
        | cv2.fisheye.CALIB_FIX_SKEW
        | cv2.fisheye.CALIB_CHECK_COND
    )
    for name in FIX_TERMS[terms:]:
        flags |= getattr(cv2.fisheye, name)
    K, D = fisheye_kd(guess, terms)
    return cv2.fisheye.calibrate(
        [obj] * len(keep),
        [views[i].reshape(1, -1, 2).astype(np.float64) for i in keep],
        size,
        K,
        D,
        flags=flags,
        criteria=_criteria(iterations),
    )


def fisheye_view_residuals(obj: np.ndarray, view: np.ndarray, K, D) -> np.ndarray:
    """A view's corner residuals (N, 2) under fixed intrinsics, its pose found anew
    (undistorted to the normalised plane, PnP, refined in pixels)."""
    import cv2

    flat = obj.reshape(-1, 3)
    norm = cv2.fisheye.undistortPoints(view.reshape(-1, 1, 2).astype(np.float64), K, D)
    _, rvec, tvec = cv2.solvePnP(flat, norm, np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
    best = None
    for _ in range(10):  # Gauss-Newton in pixels; fisheye.projectPoints gives the Jacobian
        uv, jac = cv2.fisheye.projectPoints(obj.reshape(1, -1, 3), rvec, tvec, K, D)
        res = uv.reshape(-1, 2) - view
        best = res
        J = jac[:, 8:14]  # columns: f (2), c (2), k (4), rvec (3), tvec (3), skew
        step = np.linalg.lstsq(J, -res.reshape(-1), rcond=None)[0]
        rvec, tvec = rvec + step[:3, None], tvec + step[3:, None]
        if np.abs(step).max() < 1e-10:
            break
    return best


def calibrate_fisheye(
    object_points: np.ndarray,
    views: list[np.ndarray],
    size: tuple[int, int],
    guess: list[float],
    iterations: int = 100,
    min_views: int = 3,
    terms: int = 4,
) -> Calibration:
    """OPENCV_FISHEYE (fx, fy, cx, cy, k1..k4) from board views: cv2.fisheye.calibrate
    from `guess`, extrinsics recomputed, no skew, k1..k_terms free and the rest zero. A
    view that makes the problem ill-conditioned (CALIB_CHECK_COND names it) is dropped
    and the rest calibrated again; fewer than `min_views` left is RunFailed."""
    import cv2

    obj = object_points.reshape(1, -1, 3).astype(np.float64)
    keep = list(range(len(views)))
    dropped: list[dict] = []
    while True:
        if len(keep) < min_views:
            raise RunFailed(
                f"fisheye calibration: {len(keep)} views left after dropping "
                f"{len(dropped)} ill-conditioned ones (needs {min_views})"
            )
        try:
            _, K, D, rvecs, tvecs = _fisheye_fit(obj, views, keep, size, guess, terms, iterations)
        except cv2.error as exc:
            m = ILL_CONDITIONED.search(str(exc))
            if m is None or int(m.group(1)) >= len(keep):
                raise RunFailed(f"fisheye calibration failed: {str(exc).strip()}") from None
            view = keep.pop(int(m.group(1)))
            dropped.append({"view": view, "reason": "ill-conditioned (CALIB_CHECK_COND)"})
            continue
        break
    residuals = [
        cv2.fisheye.projectPoints(obj, r, t, K, D)[0].reshape(-1, 2) - views[i]
        for i, r, t in zip(keep, rvecs, tvecs, strict=True)
    ]
    rms, per = _rms(residuals)
    params = [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])]
    params += [float(x) for x in D.ravel()]
    return Calibration(params, rms, per, keep, dropped, terms=terms)


def fold_residuals(
    object_points: np.ndarray,
    views: list[np.ndarray],
    size: tuple[int, int],
    guess: list[float],
    terms: int,
    fold: int,
    folds: int = 5,
    iterations: int = 100,
) -> list[np.ndarray]:
    """The corner residuals of the views of one fold (views dealt round-robin into
    `folds`) under the fisheye fit, with `terms` free k's, of the other folds."""
    obj = object_points.reshape(1, -1, 3).astype(np.float64)
    train = [views[i] for i in range(len(views)) if i % folds != fold]
    cal = calibrate_fisheye(object_points, train, size, guess, iterations, 3, terms)
    K, D = fisheye_kd(cal.params)
    return [fisheye_view_residuals(obj, views[i], K, D) for i in range(fold, len(views), folds)]


def select_fisheye_terms(
    object_points: np.ndarray,
    views: list[np.ndarray],
    size: tuple[int, int],
    guess: list[float],
    folds: int = 5,
    iterations: int = 100,
) -> tuple[int, dict[int, float]]:
    """The fewest free k's whose cross-validated corner RMS (px) is within SELECT_SLACK of
    the best, and that held-out RMS of each count tried (0..4). The fits of every count
    and fold are independent and run on every core (cv2 releases the GIL)."""
    jobs = [(terms, fold) for terms in range(5) for fold in range(folds)]

    def job(key):
        try:
            return fold_residuals(object_points, views, size, guess, *key, folds, iterations)
        except RunFailed as exc:
            return exc

    residuals: dict[int, list] = {}
    for (terms, _), out in zip(jobs, ordered_map(job, jobs), strict=True):
        if isinstance(out, RunFailed):
            log.info("calibrate: %d distortion terms: %s", terms, out)
            residuals[terms] = None
        elif residuals.setdefault(terms, []) is not None:
            residuals[terms] += out
    scores = {t: _rms(r)[0] for t, r in residuals.items() if r is not None}
    if not scores:
        raise RunFailed("fisheye calibration failed with every count of distortion terms")
    best = min(scores.values())
    ratio, slack = SELECT_SLACK
    chosen = min(t for t, rms in scores.items() if rms <= max(best * ratio, best + slack))
    return chosen, scores


def calibrate_camera(
    model: str,
    object_points: np.ndarray,
    views: list[np.ndarray],
    size: tuple[int, int],
    guess: list[float],
    iterations: int = 100,
    min_views: int = 3,
    terms: int | str = "auto",
    folds: int = 5,
) -> Calibration:
    """The intrinsics of a COLMAP `model` from board views (see the module doc); `terms`:
    a fisheye's free distortion terms, or `auto` (select_fisheye_terms)."""
    if model == "PINHOLE":
        return calibrate_pinhole(object_points, views, size, guess, iterations)
    if model == "OPENCV_FISHEYE":
        scores = None
        if terms == "auto":
            terms, scores = select_fisheye_terms(
                object_points, views, size, guess, min(folds, len(views)), iterations
            )
        cal = calibrate_fisheye(
            object_points, views, size, guess, iterations, min_views, int(terms)
        )
        cal.held_out_rms_px = scores
        return cal
    raise InputError(
        f"calibrate: a {model} camera cannot be calibrated from a checkerboard "
        f"(models: {', '.join(MODELS)}); use calibrate.source=nominal"
    )


# --------------------------------------------------------------------------- stage


def detect_clip(video: Path, board: Board, conf: Conf) -> tuple[list[int], dict[int, np.ndarray]]:
    """The frame indices searched and the corners found, by frame index."""
    import cv2

    from formats.video import read_frames

    def detect(frame):
        index, _, rgb = frame
        return index, find_corners(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), board, conf.detector)

    tried, found = [], {}
    for index, corners in ordered_map(detect, read_frames(video, stride=conf.stride)):
        tried.append(index)
        if corners is not None:
            found[index] = corners
    return tried, found


def from_checkerboard(conf: Conf, nominal: dict, camera_json: Path, clip: Path | None):
    """(camera dict, calibration record) calibrated from the clip."""
    model = nominal["model"]
    if model not in MODELS:
        raise InputError(
            f"{camera_json}: a {model} camera cannot be calibrated from a checkerboard "
            f"(models: {', '.join(MODELS)}); use calibrate.source=nominal"
        )
    if clip is None:
        missing = Path(camera_json).parent / CLIP_DIR
        raise InputError(f"{missing}: missing (calibrate.source=checkerboard needs the clip)")
    clip = Path(clip)
    board = read_board(clip / BOARD)
    video = clip / DATASET.video
    if not video.is_file():
        raise InputError(f"{video}: missing (the checkerboard clip's video)")
    tried, found = detect_clip(video, board, conf)
    if not found:
        raise InputError(
            f"{clip / BOARD}: the board was found in none of the {len(tried)} frames tried; "
            f"its inner_corners [{board.columns}, {board.rows}] may not match what is seen"
        )
    if len(found) < conf.min_frames:
        raise InputError(
            f"{video}: the board was found in {len(found)} of the {len(tried)} frames tried "
            f"(frames {sorted(found)}; needs calibrate.min_frames = {conf.min_frames})"
        )
    frames = sorted(found)
    size = (int(nominal["width"]), int(nominal["height"]))
    cal = calibrate_camera(
        model,
        board.object_points(),
        [found[i] for i in frames],
        size,
        [float(p) for p in nominal["params"]],
        conf.max_iterations,
        conf.min_frames,
        conf.distortion_terms,
        conf.folds,
    )
    camera = {"model": model, "width": size[0], "height": size[1], "params": cal.params}
    record = {
        "source": "checkerboard",
        "model": model,
        "reprojection_rms_px": cal.rms_px,
        "detector": conf.detector,
        "frames_tried": tried,
        "frames_found": frames,
        "frames_used": [frames[i] for i in cal.used],
        "frames_dropped": [
            {"frame": frames[d["view"]], "reason": d["reason"]} for d in cal.dropped
        ],
        "per_frame_rms_px": {
            str(frames[i]): rms for i, rms in zip(cal.used, cal.per_frame_rms_px, strict=True)
        },
        "distortion_terms": cal.terms,
        "held_out_rms_px": (
            None
            if cal.held_out_rms_px is None
            else {str(t): rms for t, rms in cal.held_out_rms_px.items()}
        ),
        "board": board.to_json(),
        "clip": str(clip),
    }
    return camera, record


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    camera_json = Path(inputs["nominal"])
    nominal = read_json_object(camera_json, "a COLMAP camera {model, width, height, params}")
    camera_from_json(nominal, str(camera_json))
    nominal = {k: nominal[k] for k in ("model", "width", "height", "params")}
    source = conf.source
    if source == "auto":
        # An inspector who filmed a board calibrates from it (a 360° camera takes none).
        source = "checkerboard" if inputs.get("clip") is not None else "nominal"
    if source == "nominal":
        camera = nominal
        record = {"source": "nominal", "model": nominal["model"]}
    else:
        camera, record = from_checkerboard(conf, nominal, camera_json, inputs.get("clip"))
        log.info(
            "calibrate: %s from %d of %d frames, RMS %.3f px",
            camera["model"],
            len(record["frames_used"]),
            len(record["frames_tried"]),
            record["reprojection_rms_px"],
        )
    record.update(camera=camera, nominal=nominal)
    write_camera(out_dir / RUN.camera, camera)
    write_json(out_dir / RUN.calibration, record)
    return out_dir / RUN.camera
