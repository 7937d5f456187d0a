"""The checkerboard calibration clip and the nominal camera's error (issue 12)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

from formats.board import read_board
from formats.observed import read_camera
from formats.video import read_frames
from sim.board_clip import board_views, clip_board, view_fits
from sim.camera_models import CameraModel, project
from sim.dataset import nominal_camera
from sim.render import render_dataset
from sim.seeding import stream
from sim.spec import CalibrationClip, SpecError, parse_spec

SCENES = Path(__file__).resolve().parents[2] / "scenes"
VIEWS = 8


def tiny_data() -> dict:
    data = tomllib.loads((SCENES / "tiny.toml").read_text())
    data["render"].update(frames=2, spp=2)
    data["probe"]["camera"].update(
        width=192,
        height=192,
        calibration_error={"focal": 0.02, "principal_point": 0.01, "distortion": 0.01},
        calibration_clip={"square": "1 mm", "frames": VIEWS, "spp": 8},
    )
    return data


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, variant):
    data = tiny_data()
    out = tmp_path_factory.mktemp("clip") / "tiny-clip"
    render_dataset(parse_spec(data), out, source=data)
    return out


def test_clip_files_and_truth(dataset):
    clip = dataset / "observed" / "calibration" / "checkerboard"
    board = read_board(clip / "board.json")
    assert (board.columns, board.rows, board.square_m, board.frames) == (9, 6, 0.001, VIEWS)
    assert sum(1 for _ in read_frames(clip / "video.mp4")) == VIEWS
    views = json.loads((dataset / "truth/calibration/checkerboard/views.json").read_text())
    assert np.array(views["cam_from_board"]).shape == (VIEWS, 4, 4)
    # truth/camera.json is the camera of the true model; the nominal one misses it.
    true = read_camera(dataset / "truth" / "camera.json")
    model = pycolmap.Reconstruction(str(dataset / "truth" / "model"))
    assert np.allclose(model.cameras[1].params, true.params)
    nominal = read_camera(dataset / "observed" / "camera.json")
    focal = np.array(nominal.params[:2]) / np.array(true.params[:2]) - 1
    assert 1e-4 < np.abs(focal).max() < 0.1


def test_rendered_corners_land_on_the_true_projection(dataset):
    """What a detector finds in the rendered clip is where the true camera projects the
    board's corners (COLMAP pixel centres at +0.5, OpenCV's at 0)."""
    clip = dataset / "observed" / "calibration" / "checkerboard"
    board = read_board(clip / "board.json")
    true = read_camera(dataset / "truth" / "camera.json")
    cam = CameraModel(true.model.name, true.width, true.height, tuple(true.params))
    views = json.loads((dataset / "truth/calibration/checkerboard/views.json").read_text())
    obj, errors = board.object_points(), []
    for k, _, frame in read_frames(clip / "video.mp4"):
        grey = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        flags = cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE
        found, corners = cv2.findChessboardCornersSB(grey, (board.columns, board.rows), flags=flags)
        if not found:
            continue
        pose = np.array(views["cam_from_board"][k])
        u, v = project(cam, *(obj @ pose[:3, :3].T + pose[:3, 3]).T)
        truth = np.stack([u, v], -1) - 0.5
        d = np.linalg.norm(corners.reshape(-1, 1, 2) - truth[None], axis=2).min(1)
        errors.append(d)
    assert len(errors) >= VIEWS - 2
    assert np.median(np.concatenate(errors)) < 0.25


@pytest.mark.parametrize(
    "cam",
    [
        CameraModel("PINHOLE", 640, 480, (500.0, 500.0, 320.0, 240.0)),
        CameraModel("OPENCV_FISHEYE", 640, 480, (229.0, 229.0, 320.0, 240.0, 0, 0, 0, 0), 1.05),
    ],
    ids=["pinhole", "fisheye"],
)
def test_views_keep_the_whole_board_in_the_image(cam):
    clip = CalibrationClip(square="2 mm", frames=30)
    views = board_views(cam, clip, stream(3, "checkerboard"))
    board = clip_board(clip)
    assert len(views) == 30
    assert all(view_fits(cam, board, v, 0.0) for v in views)
    assert np.allclose(views[0][:3, :3], np.eye(3))  # the first view square-on
    tilts = [math.degrees(math.acos(v[2, 2])) for v in views[1:]]
    assert max(tilts) > 30  # tilted views, which focal length needs


def test_a_number_is_the_shorthand_of_the_table():
    data = tiny_data()
    true = CameraModel("OPENCV_FISHEYE", 192, 192, (70.0, 70.0, 96.0, 96.0, 0, 0, 0, 0), 1.3)
    data["probe"]["camera"]["calibration_error"] = 0.01
    short = nominal_camera(parse_spec(data), true)
    table = {"focal": 0.01, "principal_point": 0.01, "distortion": 0.001}
    data["probe"]["camera"]["calibration_error"] = table
    assert nominal_camera(parse_spec(data), true) == short
    data["probe"]["camera"]["calibration_error"] = 0
    assert nominal_camera(parse_spec(data), true) == true


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"inner_corners": [6, 6]}, "inner_corners"),
        ({"max_tilt": "80 deg"}, "max_tilt"),
        ({"colour": 1}, "colour"),
    ],
)
def test_bad_clip_is_refused_with_its_field(change, words):
    data = tiny_data()
    data["probe"]["camera"]["calibration_clip"].update(change)
    with pytest.raises(SpecError, match=words):
        parse_spec(data)


def test_a_360_camera_takes_no_clip():
    data = tomllib.loads((SCENES / "tiny-360.toml").read_text())
    data["probe"]["camera"]["calibration_clip"] = {"square": "20 mm"}
    with pytest.raises(SpecError, match="calibration_clip"):
        parse_spec(data)


def test_neither_the_frames_nor_the_clip_make_mitsuba_round_the_sample_count(tmp_path, variant):
    """A count the multijitter grid does not hold (5 → 2 × 3) passed to each render made
    Mitsuba round it up and warn once per frame (stress-stainless-shake's clip at 32)."""
    import mitsuba as mi

    class Caught(mi.Appender):
        def __init__(self):
            mi.Appender.__init__(self)
            self.lines = []

        def append(self, level, text):
            self.lines.append(text)

        def log_progress(self, *args):
            pass

    data = tiny_data()
    data["render"].update(frames=2, spp=5)
    data["probe"]["camera"]["calibration_clip"].update(frames=4, spp=5)
    caught = Caught()
    logger = mi.logger()
    logger.add_appender(caught)
    try:
        render_dataset(parse_spec(data), tmp_path / "tiny-5spp", source=data)
    finally:
        logger.remove_appender(caught)
    assert (tmp_path / "tiny-5spp" / "observed" / "calibration" / "checkerboard").is_dir()
    assert not [line for line in caught.lines if "rounded" in line.lower()]
