"""Trajectories: along the centreline, offset and tilt as asked, shake as asked, seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.centreline import build_centreline
from sim.motion import frame_times, make_trajectory
from sim.spec import parse_spec


def trajectory(d: dict):
    spec = parse_spec(d)
    cl = build_centreline(spec.pipe)
    return spec, cl, make_trajectory(spec, cl)


def test_same_seed_same_path_other_seed_other_path(tiny_dict):
    spec, _, a = trajectory(tiny_dict)
    t = frame_times(spec)
    _, _, b = trajectory(tiny_dict)
    assert np.array_equal(a.world_from_cam(t), b.world_from_cam(t))
    tiny_dict["seed"] = 99
    _, _, c = trajectory(tiny_dict)
    assert not np.allclose(a.world_from_cam(t), c.world_from_cam(t))


def test_travel_offset_and_tilt(tiny_dict):
    tiny_dict["motion"].update(
        speed_variation=0.8, offset="2 mm", offset_angle="180 deg", tilt="5 deg", shake=[]
    )
    spec, cl, tr = trajectory(tiny_dict)
    t = np.linspace(0, spec.motion.total_duration(), 201)
    assert tr.s(t)[0] == pytest.approx(0.005) and tr.s(t)[-1] == pytest.approx(0.045)
    assert (np.diff(tr.s(t)) >= 0).all()  # stop-and-go, never backwards
    poses = tr.world_from_cam(t)
    # Pipe along +X, offset toward θ = 180° (down): z = -2 mm, y = 0.
    assert np.allclose(poses[:, 2, 3], -0.002) and np.allclose(poses[:, 1, 3], 0.0)
    axis = poses[:, :3, 2]
    assert np.degrees(np.arccos(axis[:, 0])) == pytest.approx(np.full(201, 5.0))
    assert (axis[:, 2] < 0).all()  # tilted toward the bottom
    # Image "down" (+y) points to the bottom of the pipe for an axial mount.
    assert (poses[:, 2, 1] < -0.99).all()


def test_shake_has_the_requested_rms(tiny_dict):
    tiny_dict["motion"].update(
        offset="0 mm", tilt="0 deg", duration="200 s", speed="0.1 mm/s", start="0 mm"
    )
    tiny_dict["motion"].pop("length")
    tiny_dict["motion"]["shake"] = [
        {"frequencies": ["2 Hz", "6 Hz"], "translation": "0.3 mm", "rotation": "1 deg"}
    ]
    spec, _, tr = trajectory(tiny_dict)
    t = np.linspace(0, 200, 40001)
    poses = tr.world_from_cam(t)
    radial = np.hypot(poses[:, 1, 3], poses[:, 2, 3])
    assert np.sqrt(np.mean(radial**2)) == pytest.approx(0.0003, rel=0.15)
    # Rotation about the camera x axis: angle of the optical axis out of the XY plane.
    pitch = np.degrees(np.arcsin(poses[:, 2, 2]))
    assert np.sqrt(np.mean(pitch**2)) == pytest.approx(1.0, rel=0.2)
    # Its spectrum sits in the band.
    spectrum = np.abs(np.fft.rfft(poses[:, 1, 3]))
    freqs = np.fft.rfftfreq(len(t), t[1] - t[0])
    power_in_band = spectrum[(freqs > 1.9) & (freqs < 6.1)] ** 2
    assert power_in_band.sum() > 0.95 * (spectrum[1:] ** 2).sum()


def test_transverse_mount_hangs_upright_in_a_shaft(tiny_dict):
    tiny_dict["pipe"] = {
        "section": "round",
        "diameter": "1 m",
        "inclination": "-90 deg",
        "segments": [{"type": "straight", "length": "3 m"}],
    }
    tiny_dict["defects"] = []
    tiny_dict["probe"]["mount"] = "transverse"
    tiny_dict["motion"] = {"length": "1 m", "speed": "0.1 m/s"}
    spec, _, tr = trajectory(tiny_dict)
    pose = tr.world_from_cam(np.array([1.0]))[0]
    assert pose[2, 3] == pytest.approx(-0.1)  # 100 mm down the shaft
    assert np.allclose(pose[:3, 1], [0, 0, -1])  # image down = world down
    assert np.allclose(pose[:3, 2], [1, 0, 0])  # looking toward θ = 0 (+X)


def test_crawler_bumps_jolt_upward(tiny_dict):
    tiny_dict["motion"].update(offset="0 mm", tilt="0 deg", shake=[])
    tiny_dict["motion"]["bumps"] = {"spacing": "10 mm", "height": "0.5 mm", "length": "4 mm"}
    spec, _, tr = trajectory(tiny_dict)
    t = np.linspace(0, spec.motion.total_duration(), 2001)
    z = tr.world_from_cam(t)[:, 2, 3]
    assert z.max() == pytest.approx(0.0005, rel=1e-3) and z.min() == pytest.approx(0.0, abs=1e-9)
    assert math.isclose(frame_times(spec)[1] - frame_times(spec)[0], 0.1)
