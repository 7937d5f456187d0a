"""The probe's laser ring: spec checks, Mitsuba's stripe against the truth stripes, robot steps."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from formats.laser import read_laser, read_stripe
from formats.steps import read_steps
from formats.tum import read_tum
from sim.laser import laser_geometry, ray_directions, stripe_azimuths
from sim.motion import frame_times
from sim.spec import SCENES_DIR, SpecError, parse_spec


def tiny_laser(**laser) -> dict:
    data = tomllib.loads((SCENES_DIR / "tiny-laser.toml").read_text())
    data["probe"]["laser"].update(laser)
    return data


def stripe_errors(image: np.ndarray, stripe: dict, centre: tuple[float, float]) -> np.ndarray:
    """Radial offset (px) of the red peak from each visible truth pixel, along the line
    from the image centre (a plain 002-style radial scan with a thresholded centroid)."""
    red = image[..., 0].astype(float) - image[..., 1].astype(float)
    cx, cy = centre
    errors = []
    for u, v in stripe["pixels"][stripe["visible"]]:
        d = np.array([u - cx, v - cy])
        r = float(np.linalg.norm(d))
        rs = r + np.arange(-4, 4.001, 0.05)
        # Array index = COLMAP pixel coordinate - 0.5.
        vals = map_coordinates(
            red, [cy + rs * d[1] / r - 0.5, cx + rs * d[0] / r - 0.5], order=1, mode="nearest"
        )
        vals = np.clip(vals - np.median(vals), 0, None)
        if vals.max() <= 5:
            continue
        w = vals * (vals > 0.5 * vals.max())
        errors.append((rs * w).sum() / w.sum() - r)
    return np.array(errors)


def render_frame(data: dict, k: int = 0):
    from sim.render import FrameRenderer
    from sim.scene import build_scene_model

    spec = parse_spec(data)
    model = build_scene_model(spec)
    times = frame_times(spec)
    renderer = FrameRenderer(model, times)
    image, _ = renderer.render(k)
    pose = model.trajectory.world_from_cam(times[k : k + 1])[0]
    stripe = renderer.mitsuba.stripe(pose, stripe_azimuths(360))
    return image, stripe, model.camera.params[2:4]


# --------------------------------------------------------------------------- spec


def test_a_plane_behind_the_camera_is_refused():
    with pytest.raises(SpecError, match=r"probe\.laser\.opening_angle: .*outside the camera"):
        parse_spec(tiny_laser(opening_angle="300 deg"), "x.toml")


def test_a_cone_that_misses_the_view_is_refused():
    # A narrow forward cone from 8 mm meets the 10 mm wall far ahead but inside 95 deg,
    # so it is accepted; a cone turned backwards (260 deg) meets it behind the lens.
    parse_spec(tiny_laser(opening_angle="60 deg"))
    with pytest.raises(SpecError, match="probe.laser.opening_angle"):
        parse_spec(tiny_laser(opening_angle="260 deg", baseline="1 mm"))


def test_laser_fields_are_checked():
    with pytest.raises(SpecError, match=r"probe\.laser\.power: expected a power"):
        parse_spec(tiny_laser(power=5))
    with pytest.raises(SpecError, match=r"probe\.laser\.flux: unknown key"):
        parse_spec(tiny_laser(flux="1 W"))
    data = tiny_laser()
    data["probe"]["mount"] = "transverse"
    with pytest.raises(SpecError, match="axial"):
        parse_spec(data)


def test_geometry_follows_the_formats_contract():
    spec = parse_spec(tiny_laser(pitch="2 deg", yaw="-1 deg", offset=["0.3 mm", "0.1 mm"]))
    actual, nominal = laser_geometry(spec), laser_geometry(spec, nominal=True)
    assert np.allclose(actual.apex, [0.3e-3, 0.1e-3, 8e-3])
    assert np.allclose(nominal.axis, [0, 0, 1]) and nominal.offset_m == (0.0, 0.0)
    d = ray_directions(actual, stripe_azimuths(36))
    assert np.allclose(d @ actual.axis, 0, atol=1e-12)  # α = 180°: a plane square to the axis
    # φ = 0 toward image right, φ = 90° toward image down.
    d0 = ray_directions(nominal, np.array([0.0, math.pi / 2]))
    assert np.allclose(d0, [[1, 0, 0], [0, 1, 0]], atol=1e-12)


def test_steps_motion_is_checked():
    data = tiny_laser()
    data["motion"]["shake"] = [{"frequencies": ["1 Hz", "2 Hz"], "translation": "0.1 mm"}]
    with pytest.raises(SpecError, match="no shake"):
        parse_spec(data)
    data = tiny_laser()
    del data["motion"]["step"]
    with pytest.raises(SpecError, match=r"motion\.step"):
        parse_spec(data)


# --------------------------------------------------------------------------- render


def test_stripe_is_rendered_where_the_truth_says(variant):
    image, stripe, centre = render_frame(tiny_laser())
    assert stripe["visible"].mean() > 0.9
    err = stripe_errors(image, stripe, centre)
    assert len(err) > 0.9 * stripe["visible"].sum()  # no gaps around the ring
    assert np.median(np.abs(err)) < 0.7 and np.percentile(np.abs(err), 95) < 1.5


def test_a_misaligned_laser_moves_the_stripe(variant):
    image, stripe, centre = render_frame(tiny_laser(pitch="12 deg", yaw="0 deg"))
    _, aligned, _ = render_frame(tiny_laser(pitch="0 deg", yaw="0 deg", offset=["0 mm", "0 mm"]))
    moved = np.linalg.norm(stripe["pixels"] - aligned["pixels"], axis=1)
    assert np.nanmax(moved) > 3  # the geometry moved it ...
    own = np.median(np.abs(stripe_errors(image, stripe, centre)))
    other = np.median(np.abs(stripe_errors(image, aligned, centre)))
    assert own < 0.7 < 1.5 < other  # ... and so did Mitsuba


# --------------------------------------------------------------------------- dataset


@pytest.fixture(scope="module")
def laser_dataset(tmp_path_factory, variant):
    from sim.render import render_dataset

    data = tiny_laser()
    data["render"]["frames"] = 3
    out = tmp_path_factory.mktemp("laser") / "tiny-laser"
    render_dataset(parse_spec(data), out, source=data)
    return out


def test_dataset_has_nominal_and_actual_laser_and_stripes(laser_dataset):
    nominal = read_laser(laser_dataset / "observed" / "laser.json")
    actual = read_laser(laser_dataset / "truth" / "laser.json")
    assert (nominal.pitch_deg, nominal.yaw_deg, nominal.offset_m) == (0.0, 0.0, (0.0, 0.0))
    assert (actual.pitch_deg, actual.yaw_deg) == (1.0, -0.5)
    assert actual.baseline_m == nominal.baseline_m == 0.008
    names = sorted(p.name for p in (laser_dataset / "truth" / "stripes").iterdir())
    assert names == ["000000.npz", "000001.npz", "000002.npz"]
    st = read_stripe(laser_dataset / "truth" / "stripes" / "000001.npz")
    assert st["points"].shape == (720, 3) and st["visible"].mean() > 0.9
    # The lit points lie on the laser plane of that frame's pose, on the 10 mm wall.
    _, poses, _ = read_tum(laser_dataset / "truth" / "trajectory.tum")
    pose = poses[1]
    cam = (st["points"] - pose[:3, 3]) @ pose[:3, :3]
    ok = np.isfinite(cam).all(axis=1)
    assert np.allclose((cam[ok] - actual.apex) @ actual.axis, 0, atol=2e-6)
    radius = np.hypot(st["points"][ok, 1], st["points"][ok, 2])  # the pipe runs along +X
    assert np.median(np.abs(radius - 0.010)) < 1e-4


def test_steps_match_the_truth_trajectory(laser_dataset):
    steps = read_steps(laser_dataset / "observed" / "steps.json")
    _, poses, _ = read_tum(laser_dataset / "truth" / "trajectory.tum")
    assert steps.step_m == 0.0005 and len(steps.positions_m) == len(poses) == 3
    z0 = poses[0][:3, 2]
    moved = poses[:, :3, 3] - poses[0][:3, 3]
    assert np.allclose(moved @ z0, steps.positions_m, atol=1e-7)
    assert np.allclose(np.cross(moved, z0), 0, atol=1e-7)  # straight along the optical axis
    assert np.allclose(poses[:, :3, :3], poses[0][:3, :3], atol=1e-9)  # no shake


def test_calibration_clip_describes_its_reference_pipe(laser_dataset):
    import json

    from formats.video import count_frames

    clip = laser_dataset / "observed" / "calibration" / "laser"
    target = json.loads((clip / "target.json").read_text())
    assert count_frames(clip / "video.mp4") == 4
    assert target["pipe"]["diameter_m"] == pytest.approx(0.022)
    assert len(target["features"]) == 6 and target["features"][0]["s_m"] == pytest.approx(0.02)
    assert np.allclose(target["stages"]["positions_m"], 0.008 + 0.0005 * np.arange(4))
