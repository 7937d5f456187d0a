"""The calibrate stage: intrinsics recovered from synthetic corners (PINHOLE and
OPENCV_FISHEYE, 0.05 px noise), from a real H.264 clip of a homography-warped board, the
nominal preset's copy, and one-line refusals of bad input."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pycolmap
import pytest

from bench.metrics.calibration import focal_error, max_displacement_px
from formats.board import Board, write_board
from formats.errors import InputError
from formats.layout import DATASET, RUN
from formats.observed import read_camera, write_camera
from formats.video import write_video
from pipeline import calibrate

BOARD = Board(11, 8, 0.01, 20)
PIN = {"model": "PINHOLE", "width": 640, "height": 480, "params": [520.0, 518.0, 321.0, 243.5]}
F = 240 / math.radians(85)  # equidistant: an 85° image circle fits the 480 px side
FISH = {
    "model": "OPENCV_FISHEYE",
    "width": 480,
    "height": 480,
    "params": [F * 1.001, F, 241.3, 238.7, 0.03, -0.01, 0.004, -0.001],
}


def rotation(axis, angle) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]


def board_poses(cam: dict, n: int, rng, max_theta: float, dist=(0.1, 0.2), tilt=0.8, fits=None):
    """n board poses (R, t: cam_from_board) seen whole by the camera: the board centre at
    up to max_theta off the axis, facing the camera within `tilt` about x and y, any turn
    about its normal. `fits(R, t)`: an extra condition (the whole board image in view)."""
    c = pycolmap.Camera(**{k: cam[k] for k in ("model", "width", "height", "params")})
    obj = BOARD.object_points()
    centre = obj.mean(0)
    poses = []
    while len(poses) < n:
        th = max_theta * math.sqrt(rng.uniform(0, 1))
        ph = rng.uniform(0, 2 * math.pi)
        d = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
        x = np.cross([0.0, 1.0, 0.0], d)
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(d, x), d], 1)
        R = R @ rotation([1, 0, 0], rng.uniform(-tilt, tilt))
        R = R @ rotation([0, 1, 0], rng.uniform(-tilt, tilt))
        R = R @ rotation([0, 0, 1], rng.uniform(-math.pi, math.pi))
        t = d * rng.uniform(*dist) - R @ centre
        pc = obj @ R.T + t
        if (pc[:, 2] <= 0).any():
            continue
        if np.arctan2(np.hypot(pc[:, 0], pc[:, 1]), pc[:, 2]).max() > max_theta:
            continue
        uv = np.asarray(c.img_from_cam(pc), float)
        inside = np.isfinite(uv).all() and (uv > 1).all()
        if not (
            inside and (uv[:, 0] < cam["width"] - 1).all() and (uv[:, 1] < cam["height"] - 1).all()
        ):
            continue
        if fits is not None and not fits(R, t):
            continue
        poses.append((R, t))
    return poses


def synthetic_views(cam: dict, n=20, seed=0, noise=0.05, max_theta=math.radians(35)):
    """The board's corners projected through `cam` (pycolmap) at n poses, with noise."""
    rng = np.random.default_rng(seed)
    c = pycolmap.Camera(**cam)
    obj = BOARD.object_points()
    views = []
    for R, t in board_poses(cam, n, rng, max_theta):
        uv = np.asarray(c.img_from_cam(obj @ R.T + t), float)
        views.append(uv + rng.normal(0, noise, uv.shape))
    return views


def guess_of(cam: dict, factor=1.02, shift=4.0) -> list[float]:
    """A nominal camera off the true one: focal by `factor`, principal point by `shift`,
    no distortion."""
    p = list(cam["params"])
    return [p[0] * factor, p[1] / factor, p[2] + shift, p[3] - shift] + [0.0] * (len(p) - 4)


@pytest.mark.parametrize(("cam", "max_theta"), [(PIN, 35.0), (FISH, 84.0)])
def test_synthetic_corners_give_back_the_camera(cam, max_theta):
    views = synthetic_views(cam, max_theta=math.radians(max_theta))
    size = (cam["width"], cam["height"])
    cal = calibrate.calibrate_camera(
        cam["model"], BOARD.object_points(), views, size, guess_of(cam)
    )
    found = {**cam, "params": cal.params}
    worst, _ = max_displacement_px(found, cam)
    print(
        f"{cam['model']}: rms {cal.rms_px:.4f} px, focal {focal_error(found, cam):.2e}, "
        f"worst {worst:.3f} px, dropped {cal.dropped}"
    )
    # 0.05 px per coordinate: an RMS distance of about 0.05·√2.
    assert cal.rms_px == pytest.approx(0.05 * math.sqrt(2), rel=0.15)
    assert focal_error(found, cam) < 0.002
    assert worst <= 0.3
    assert len(cal.per_frame_rms_px) == len(cal.used) == len(views) - len(cal.dropped)


def test_auto_distortion_terms_do_not_bend_the_rim_the_board_never_reached():
    """An equidistant fisheye (no distortion) seen by boards within 50° of its 85° image
    circle: all four k's free fit the corners as well but bend the model beyond them;
    `auto` keeps fewer terms (held-out RMS within SELECT_SLACK) and a smaller worst
    displacement over the whole image circle."""
    cam = {**FISH, "params": [F, F, 240.0, 240.0, 0.0, 0.0, 0.0, 0.0]}
    views = synthetic_views(cam, n=30, seed=3, noise=0.1, max_theta=math.radians(50))
    args = (BOARD.object_points(), views, (480, 480), guess_of(cam))
    auto = calibrate.calibrate_camera("OPENCV_FISHEYE", *args)
    free = calibrate.calibrate_camera("OPENCV_FISHEYE", *args, terms=4)
    worst = {
        name: max_displacement_px({**cam, "params": cal.params}, cam)[0]
        for name, cal in (("auto", auto), ("four", free))
    }
    print(f"auto: {auto.terms} terms, held out {auto.held_out_rms_px}, worst {worst}")
    assert set(auto.held_out_rms_px) == {0, 1, 2, 3, 4} and auto.terms < 4
    assert auto.params[4 + auto.terms :] == [0.0] * (4 - auto.terms)
    assert auto.held_out_rms_px[auto.terms] <= 1.05 * min(auto.held_out_rms_px.values()) + 0.005
    assert worst["auto"] < worst["four"] and worst["auto"] <= 0.3


def test_an_equirectangular_camera_is_refused_in_one_line():
    with pytest.raises(InputError, match="EQUIRECTANGULAR camera cannot be calibrated"):
        calibrate.calibrate_camera("EQUIRECTANGULAR", BOARD.object_points(), [], (64, 32), [])


# --------------------------------------------------------------------------- a real clip

BOARD_SQUARE_PX = 24  # a square of the drawn board
BOARD_MARGIN_PX = 24  # white quiet zone around it
SUPERSAMPLE = 4
CLIP_CAM = {"model": "PINHOLE", "width": 640, "height": 480, "params": [560.0, 557.0, 322.5, 238.0]}


def board_image() -> np.ndarray:
    """(columns + 1) × (rows + 1) squares, the first black, in a white margin."""
    s, m = BOARD_SQUARE_PX, BOARD_MARGIN_PX
    rows, cols = BOARD.rows + 1, BOARD.columns + 1
    cells = (np.add.outer(np.arange(rows), np.arange(cols)) % 2).astype(np.uint8)
    img = np.kron(cells, np.ones((s, s), np.uint8)) * 200 + 25
    return np.pad(img, m, constant_values=225)


def board_from_pixels() -> np.ndarray:
    """Board-image pixels (OpenCV: a pixel's centre at integers) → board metres: the
    first inner corner, where squares (0, 0) and (1, 1) meet, is at m + s − 0.5."""
    k = BOARD.square_m / BOARD_SQUARE_PX
    o = BOARD_MARGIN_PX + BOARD_SQUARE_PX - 0.5
    return np.array([[k, 0, -o * k], [0, k, -o * k], [0, 0, 1.0]])


def homography(cam: dict, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Board-image pixels → the camera's image in OpenCV pixels (COLMAP's − 0.5)."""
    fx, fy, cx, cy = cam["params"]
    K = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1]])
    return K @ np.column_stack([R[:, 0], R[:, 1], t]) @ board_from_pixels()


def clip_frames(cam: dict, n: int, seed: int = 3) -> list[np.ndarray]:
    """The board warped by each pose's homography, rendered at 4× and area-averaged."""
    img = board_image()
    h, w = img.shape
    outline = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], float).T - [[0.5], [0.5], [0]]

    def fits(R, t):
        q = homography(cam, R, t) @ outline
        if (q[2] <= 0).any():
            return False
        q = q[:2] / q[2]
        return bool(
            (q > 2).all() and (q[0] < cam["width"] - 2).all() and (q[1] < cam["height"] - 2).all()
        )

    rng = np.random.default_rng(seed)
    poses = board_poses(cam, n, rng, math.radians(25), (0.18, 0.3), 0.6, fits)
    a = SUPERSAMPLE
    big = np.array([[a, 0, (a - 1) / 2], [0, a, (a - 1) / 2], [0, 0, 1]])
    frames = []
    for R, t in poses:
        size = (cam["width"] * a, cam["height"] * a)
        warped = cv2.warpPerspective(
            img, big @ homography(cam, R, t), size, flags=cv2.INTER_LINEAR, borderValue=110
        )
        small = cv2.resize(warped, (cam["width"], cam["height"]), interpolation=cv2.INTER_AREA)
        frames.append(np.dstack([small] * 3))
    return frames


@pytest.fixture(scope="module")
def clip_dataset(tmp_path_factory):
    """observed/ with a nominal camera 3 % off and a 16-frame checkerboard clip."""
    obs = tmp_path_factory.mktemp("calib") / "observed"
    clip = obs / DATASET.calibration / "checkerboard"
    clip.mkdir(parents=True)
    write_video(clip / DATASET.video, iter(clip_frames(CLIP_CAM, 16)), 10.0)
    write_board(clip / "board.json", Board(BOARD.columns, BOARD.rows, BOARD.square_m, 16))
    write_camera(obs / DATASET.camera, {**CLIP_CAM, "params": guess_of(CLIP_CAM, 1.03, 6.0)})
    return obs


def run_stage(obs, out, **changes):
    conf = calibrate.Conf.model_validate(
        {**calibrate.confs["checkerboard"].model_dump(), **changes}
    )
    clip = obs / calibrate.CLIP_DIR
    inputs = {"nominal": obs / DATASET.camera, "clip": clip if clip.exists() else None}
    out.mkdir(parents=True, exist_ok=True)
    return calibrate.main(conf, inputs, out)


@pytest.mark.parametrize("detector", ["sb-subpix", "classic"])
def test_a_clip_of_a_warped_board_gives_back_the_camera(clip_dataset, tmp_path, detector):
    path = run_stage(clip_dataset, tmp_path / "run", detector=detector)
    assert path == tmp_path / "run" / RUN.camera
    found = json.loads(path.read_text())
    record = json.loads((tmp_path / "run" / RUN.calibration).read_text())
    worst, _ = max_displacement_px(found, CLIP_CAM)
    nominal_worst, _ = max_displacement_px(
        json.loads((clip_dataset / DATASET.camera).read_text()), CLIP_CAM
    )
    print(
        f"{detector}: rms {record['reprojection_rms_px']:.4f} px, focal "
        f"{focal_error(found, CLIP_CAM):.2e}, worst {worst:.3f} px (nominal {nominal_worst:.1f}), "
        f"{len(record['frames_used'])}/{len(record['frames_tried'])} frames"
    )
    assert read_camera(path).model.name == "PINHOLE" and found["width"] == 640
    assert record["source"] == "checkerboard" and record["model"] == "PINHOLE"
    assert record["frames_tried"] == list(range(16)) and len(record["frames_used"]) >= 14
    assert set(record["per_frame_rms_px"]) == {str(i) for i in record["frames_used"]}
    assert record["board"]["inner_corners"] == [BOARD.columns, BOARD.rows]
    assert record["reprojection_rms_px"] < 0.3
    assert focal_error(found, CLIP_CAM) < 0.002
    assert worst < 0.5 < nominal_worst


def test_the_default_detector_beats_the_sb_detector_alone(clip_dataset, tmp_path):
    """cornerSubPix after findChessboardCornersSB (the default) against the SB detector
    alone on these frames: lower reprojection RMS and a smaller worst displacement
    against the true camera (numbers in docs/results-003.md)."""
    rms, worst = {}, {}
    for detector in ("sb", calibrate.DETECTOR):
        path = run_stage(clip_dataset, tmp_path / detector, detector=detector)
        found = json.loads(path.read_text())
        record = json.loads((tmp_path / detector / RUN.calibration).read_text())
        rms[detector] = record["reprojection_rms_px"]
        worst[detector] = max_displacement_px(found, CLIP_CAM)[0]
    print(f"rms {rms}, worst {worst}")
    assert rms[calibrate.DETECTOR] < 0.9 * rms["sb"]
    assert worst[calibrate.DETECTOR] < worst["sb"]


def test_the_nominal_preset_copies_the_camera(clip_dataset, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    inputs = {"nominal": clip_dataset / DATASET.camera, "clip": None}
    calibrate.main(calibrate.confs["nominal"], inputs, out)
    assert json.loads((out / RUN.camera).read_text()) == json.loads(
        (clip_dataset / DATASET.camera).read_text()
    )
    assert json.loads((out / RUN.calibration).read_text())["source"] == "nominal"


def test_auto_calibrates_where_there_is_a_clip_and_keeps_the_nominal_camera_where_not(
    clip_dataset, tmp_path
):
    auto = calibrate.confs["auto"]
    for clip, source in ((clip_dataset / calibrate.CLIP_DIR, "checkerboard"), (None, "nominal")):
        out = tmp_path / source
        out.mkdir()
        calibrate.main(auto, {"nominal": clip_dataset / DATASET.camera, "clip": clip}, out)
        assert json.loads((out / RUN.calibration).read_text())["source"] == source
    nominal = json.loads((clip_dataset / DATASET.camera).read_text())
    assert json.loads((tmp_path / "nominal" / RUN.camera).read_text()) == nominal
    assert json.loads((tmp_path / "checkerboard" / RUN.camera).read_text()) != nominal


def test_too_few_frames_is_one_line_with_the_count(clip_dataset, tmp_path):
    with pytest.raises(InputError) as err:
        run_stage(clip_dataset, tmp_path / "run", stride=4, min_frames=8)
    message = str(err.value)
    assert "video.mp4: the board was found in 4 of the 4 frames tried" in message
    assert "frames [0, 4, 8, 12]" in message and "min_frames = 8" in message
    assert "\n" not in message


def test_a_board_found_nowhere_says_inner_corners_may_not_match(clip_dataset, tmp_path):
    obs = tmp_path / "observed"
    clip = obs / calibrate.CLIP_DIR
    clip.mkdir(parents=True)
    (clip / DATASET.video).symlink_to(clip_dataset / calibrate.CLIP_DIR / DATASET.video)
    write_board(clip / "board.json", Board(13, 10, 0.01, 16))
    write_camera(obs / DATASET.camera, CLIP_CAM)
    with pytest.raises(InputError) as err:
        run_stage(obs, tmp_path / "run", stride=5)
    assert "board.json: the board was found in none of the 4 frames tried" in str(err.value)
    assert "inner_corners [13, 10] may not match" in str(err.value)
    assert "\n" not in str(err.value)


def test_a_missing_clip_names_the_path(tmp_path):
    obs = tmp_path / "observed"
    obs.mkdir()
    write_camera(obs / DATASET.camera, CLIP_CAM)
    with pytest.raises(InputError) as err:
        run_stage(obs, tmp_path / "run")
    assert str(err.value) == (
        f"{obs / 'calibration' / 'checkerboard'}: missing (calibrate.source=checkerboard "
        "needs the clip)"
    )


def test_an_equirectangular_nominal_camera_with_a_checkerboard_is_refused(tmp_path):
    obs = tmp_path / "observed"
    obs.mkdir()
    write_camera(
        obs / DATASET.camera,
        {"model": "EQUIRECTANGULAR", "width": 64, "height": 32, "params": [64, 32]},
    )
    with pytest.raises(InputError, match="EQUIRECTANGULAR camera cannot be calibrated"):
        run_stage(obs, tmp_path / "run")
