"""Camera calibration metrics on analytic cameras: zero for the same camera, the shift of
a shifted principal point, a fisheye's valid image circle, the scorer's calibration.*
metrics and the true camera read from truth/camera.json or, for older datasets, the
truth's COLMAP model."""

from __future__ import annotations

import math

import numpy as np
import pycolmap
import pytest

from bench.catalogue import is_known
from bench.metrics.calibration import (
    focal_error,
    image_circle_theta,
    max_displacement_px,
    principal_point_error,
)
from bench.score import camera_metrics
from bench.truth import Truth, true_camera
from formats.layout import DATASET
from formats.observed import write_camera

PIN = {"model": "PINHOLE", "width": 640, "height": 480, "params": [500.0, 502.0, 320.0, 240.0]}
F = 240 / math.radians(85)
FISH = {
    "model": "OPENCV_FISHEYE",
    "width": 480,
    "height": 480,
    "params": [F, F, 240.0, 240.0, 0.02, -0.005, 0.0, 0.0],
}


def with_params(cam: dict, **changes: float) -> dict:
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"]
    p = list(cam["params"])
    for key, value in changes.items():
        p[names.index(key)] = value
    return {**cam, "params": p}


@pytest.mark.parametrize("cam", [PIN, FISH])
def test_the_same_camera_scores_zero(cam):
    worst, params = max_displacement_px(cam, cam)
    assert worst == pytest.approx(0, abs=1e-9)
    assert focal_error(cam, cam) == 0 and principal_point_error(cam, cam) == 0
    assert params["pixels"] > 10_000 and params["unprojectable"] == 0


def test_a_shifted_principal_point_displaces_every_pixel_by_the_shift():
    shifted = with_params(PIN, cx=323.0, cy=236.0)
    worst, params = max_displacement_px(shifted, PIN)
    assert worst == pytest.approx(5.0, abs=1e-9)
    assert params["median_px"] == pytest.approx(5.0, abs=1e-9)
    assert principal_point_error(shifted, PIN) == pytest.approx(5.0)
    assert focal_error(shifted, PIN) == 0


def test_a_focal_error_is_the_larger_one_and_grows_to_the_image_corner():
    longer = with_params(PIN, fx=505.0, fy=502.5)
    assert focal_error(longer, PIN) == pytest.approx(0.01)
    worst, _ = max_displacement_px(longer, PIN)
    # Pixel (0, 0): 320 px left of the centre and 240 above, scaled by 1 % and 0.1 %.
    assert worst == pytest.approx(math.hypot(320 * 0.01, 240 * 0.5 / 502), rel=1e-9)


def test_a_fisheye_is_sampled_within_its_image_circle():
    assert image_circle_theta(FISH) == pytest.approx(
        # θ where θ(1 + k1 θ² + k2 θ⁴) = 240 / f
        float(
            np.interp(
                240 / F,
                [t * (1 + 0.02 * t**2 - 0.005 * t**4) for t in np.linspace(0, 1.6, 20001)],
                np.linspace(0, 1.6, 20001),
            )
        ),
        abs=1e-4,
    )
    # A k1 error moves a ray at θ by f·Δk1·θ³: largest at the circle's edge.
    other = with_params(FISH, k1=0.021)
    worst, params = max_displacement_px(other, FISH)
    theta = params["max_theta_rad"]
    assert worst == pytest.approx(F * 0.001 * theta**3, rel=2e-2)
    # Not the image corners, which lie outside the circle (past 90° here).
    assert params["pixels"] < 0.8 * 257 * 257


def test_a_camera_of_another_size_is_refused():
    with pytest.raises(ValueError, match="a 320×240 camera against a 640×480 true one"):
        max_displacement_px({**PIN, "width": 320, "height": 240}, PIN)


def truth_with(camera: dict | None, nominal: dict | None) -> Truth:
    return Truth(
        root=None,
        times=np.zeros(0),
        poses=np.zeros((0, 4, 4)),
        centreline={},
        atlas_info={},
        defects=[],
        camera=camera,
        nominal_camera=nominal,
    )


def test_the_scorer_reports_calibration_metrics_by_source():
    nominal = with_params(PIN, fx=510.0, cx=326.0)
    calibrated = with_params(PIN, fx=500.2, cx=320.1)
    record = {"source": "checkerboard", "reprojection_rms_px": 0.07, "frames_used": [0, 1, 2]}
    got = {m.name: m for m in camera_metrics(truth_with(PIN, nominal), calibrated, record)}
    assert set(got) == {
        "calibration.focal_error",
        "calibration.principal_point_error",
        "calibration.max_displacement_px",
        "calibration.reprojection_rms_px",
        "calibration.nominal_max_displacement_px",
    }
    assert all(is_known(name) for name in got)
    assert got["calibration.focal_error"].value == pytest.approx(0.2 / 500)
    assert got["calibration.principal_point_error"].value == pytest.approx(0.1)
    assert got["calibration.reprojection_rms_px"].value == 0.07
    assert got["calibration.max_displacement_px"].params["source"] == "checkerboard"
    assert (
        got["calibration.max_displacement_px"].value
        < 1
        < got["calibration.nominal_max_displacement_px"].value
    )
    # The nominal camera used as it is: no reprojection RMS, the same displacement twice.
    got = {m.name: m for m in camera_metrics(truth_with(PIN, nominal), nominal, None)}
    assert "calibration.reprojection_rms_px" not in got
    assert got["calibration.max_displacement_px"].value == pytest.approx(
        got["calibration.nominal_max_displacement_px"].value
    )
    # No true camera: nothing to score against, so no calibration metric at all.
    assert camera_metrics(truth_with(None, nominal), calibrated, record) == []


def test_the_true_camera_is_truth_camera_json_else_the_truth_models(tmp_path):
    truth = tmp_path / "truth"
    model = truth / DATASET.model
    model.mkdir(parents=True)
    rec = pycolmap.Reconstruction()
    rec.add_camera(
        pycolmap.Camera(
            model="OPENCV_FISHEYE", width=480, height=480, params=FISH["params"], camera_id=1
        )
    )
    rec.write(str(model))
    assert true_camera(truth) == FISH
    write_camera(truth / DATASET.camera, PIN)
    assert true_camera(truth) == PIN
    assert true_camera(tmp_path / "nothing") is None
