"""The laser-profile method end to end on a synthetic observed folder: a fisheye in a
round pipe, its laser plane drawn as a red stripe, stepped by a robot."""

from __future__ import annotations

import math

import numpy as np
import pycolmap
import pytest

from formats.files import read_json_object
from formats.laser import Laser, write_laser
from formats.layout import DATASET, RUN
from formats.observed import write_camera, write_inspection
from formats.steps import Steps, write_steps
from formats.video import write_video
from pipeline.laser_geometry import project_points
from pipeline.runner import reconstruct

W, H, R, STEP = 320, 240, 0.02, 0.0005
TRUE = Laser(baseline_m=0.012, pitch_deg=0.6, yaw_deg=-0.4)


def camera() -> dict:
    f = 120 / math.radians(95)
    return {
        "model": "OPENCV_FISHEYE",
        "width": W,
        "height": H,
        "params": [f, f, W / 2, H / 2, 0.0, 0.0, 0.0, 0.0],
    }


def frame_image(rng, cam, k: int, hole: bool) -> np.ndarray:
    """The stripe where the true laser plane meets the pipe wall (axis z, off-centre by
    (0.6, −0.4) mm from the camera), a hole cutting it in the middle frames."""
    psi = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    xy = np.array([0.0006, -0.0004]) + R * np.stack([np.cos(psi), np.sin(psi)], 1)
    a, n = TRUE.apex, TRUE.axis
    z = (n @ a - xy @ n[:2]) / n[2]
    pix = project_points(cam, np.column_stack([xy, z]))
    d = pix - [W / 2, H / 2]
    ang, rad = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi), np.hypot(d[:, 0], d[:, 1])
    order = np.argsort(ang)
    v, u = np.mgrid[0:H, 0:W] + 0.5
    du, dv = u - W / 2, v - H / 2
    phi = np.mod(np.arctan2(dv, du), 2 * np.pi)
    rc = np.interp(phi, ang[order], rad[order], period=2 * np.pi)
    stripe = 150 * np.exp(-((np.hypot(du, dv) - rc) ** 2) / (2 * 1.2**2))
    if hole:
        stripe[(phi > 0.5) & (phi < 0.6)] = 0
    img = np.full((H, W, 3), 50.0) + rng.normal(0, 2, (H, W, 3))
    img[..., 0] += stripe
    return np.clip(img, 0, 255).astype(np.uint8)


def observed(tmp_path, n=12, dark=(), lose_laser=False):
    obs = tmp_path / "observed"
    obs.mkdir()
    write_camera(obs / DATASET.camera, camera())
    write_inspection(
        obs / DATASET.inspection, {"section": "round", "diameter_m": 2 * R, "frame_rate_hz": 10.0}
    )
    write_laser(obs / DATASET.laser, Laser(baseline_m=0.012))
    write_steps(obs / DATASET.steps, Steps(STEP, np.arange(n) * STEP))
    cam = pycolmap.Camera(
        model="OPENCV_FISHEYE", width=W, height=H, params=camera()["params"], camera_id=1
    )
    rng = np.random.default_rng(0)
    frames = []
    for k in range(n):
        img = frame_image(rng, cam, k, hole=4 <= k < 8)
        if k in dark or lose_laser:
            img = np.full_like(img, 10)
        frames.append(img)
    write_video(obs / DATASET.video, iter(frames), 10.0)
    return tmp_path


def test_laser_profile_end_to_end(tmp_path):
    data = observed(tmp_path, dark={2})
    result = reconstruct(data, "laser-profile", tmp_path / "run")
    assert result.status == "complete", result.reason
    run = tmp_path / "run"
    with np.load(run / RUN.profiles) as p:
        assert list(p["frame"]) == list(range(12))
        assert not p["usable"][2] and p["reason"][2] == "no stripe"
        assert p["usable"].sum() == 11
        o = p["offsets"]
        assert len(o) == 13 and o[3] == o[2]  # the dark frame's profile is empty
        usable = p["usable"]
        # The nominal laser (no calibration clip) is 0.6° off: the diameter stays close.
        assert np.abs(p["diameter"][usable] - 2 * R).max() < 2e-4
        assert np.nanmax(p["ovality"]) < 0.01
        w = p["points_world"][o[5] : o[6]]
        np.testing.assert_allclose(np.median(w[:, 2]), 0.012 + 5 * STEP, atol=5e-4)
        np.testing.assert_allclose(p["axis_world"][usable], [[0, 0, 1]] * 11, atol=0.02)
    record = read_json_object(run / "laser_calibration.json", "")
    assert record["calibrated"] is False and record["reason"] == "no calibration clip"
    defects = read_json_object(run / RUN.profile_defects, "")
    holed = {
        f["frame"] for f in defects["frames"] if any(d["kind"] == "missing" for d in f["defects"])
    }
    assert holed == {4, 5, 6, 7}
    sizes = [
        d["extent_m"] for f in defects["frames"] for d in f["defects"] if d["kind"] == "missing"
    ]
    # The hole cuts 0.1 rad of the image (2 mm of the ring); lines within a pixel or two
    # of its edges (and the video's 4:2:0 chroma) still see stripe: 1.3 mm measured.
    assert all(0.001 < s < 0.0021 for s in sizes), sizes
    rec = pycolmap.Reconstruction(str(run / RUN.sparse))
    assert rec.num_reg_images() == 12
    from formats.ply import read_ply

    vertices, faces = read_ply(run / RUN.mesh)
    assert len(vertices) > 3000 and faces is not None and len(faces) > 5000


def test_too_few_usable_rings_fail_the_run_with_the_count(tmp_path):
    data = observed(tmp_path, n=6, lose_laser=True)
    result = reconstruct(data, "laser-profile", tmp_path / "run")
    assert result.status == "failed"
    assert "only 0 of 6 frames have a usable laser ring" in result.reason


def test_missing_steps_is_one_line(tmp_path):
    data = observed(tmp_path, n=4)
    (data / "observed" / DATASET.steps).write_text('{"step_m": 0.0005, "positions_m": [0.0]}')
    result = reconstruct(data, "laser-profile", tmp_path / "run")
    assert result.status == "failed"
    assert "positions_m' has 1 positions for 4 video frames" in result.reason


@pytest.mark.parametrize(
    "text, field", [("{}", "baseline_m"), ('{"baseline_m": -1}', "baseline_m")]
)
def test_bad_laser_json_fails_in_one_line(tmp_path, text, field):
    data = observed(tmp_path, n=3)
    (data / "observed" / DATASET.laser).write_text(text)
    result = reconstruct(data, "laser-profile", tmp_path / "run")
    assert result.status == "failed" and field in result.reason and "laser.json" in result.reason
