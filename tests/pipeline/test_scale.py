"""Scale from the known size: global (001) and following a drifting scale along the pipe."""

from __future__ import annotations

import math

import numpy as np
import pycolmap
import pytest

from pipeline.fitting import Path3
from pipeline.scale import Conf, local_scales, measure_scale, rescale_along_path

CONF = Conf(slice_sizes=1.0, min_points=30, smooth_sections=3)


def drifted_model(drift: float):
    """A straight 15 mm pipe 0.3 m long, reconstructed at scale 0.01 m^-1·(1 + drift·x):
    the further along, the larger the model, as monocular SfM drifts."""
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 0.3, 20000)
    phi = rng.uniform(0, 2 * math.pi, len(x))
    wall = np.stack([x, 0.0075 * np.cos(phi), 0.0075 * np.sin(phi)], 1)
    cams = np.stack([np.linspace(0.0, 0.25, 60), np.zeros(60), np.full(60, -0.002)], 1)

    def warp(p):  # model units: 100 per metre, growing along x
        k = 100 * (1 + drift * p[:, 0] / 0.3)
        along = 100 * (p[:, 0] + drift * p[:, 0] ** 2 / 0.6)
        return np.stack([along, k * p[:, 1], k * p[:, 2]], 1)

    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera(
        model="PINHOLE", width=100, height=100, params=[50, 50, 50, 50], camera_id=1
    )
    rec.add_camera_with_trivial_rig(cam)
    for i, c in enumerate(warp(cams)):
        image = pycolmap.Image(name=f"{i:06d}.png", camera_id=1, image_id=i + 1)
        rec.add_image_with_trivial_frame(
            image, pycolmap.Rigid3d(np.hstack([np.eye(3), -c[:, None]]))
        )
    for p in warp(wall):
        rec.add_point3D(p, pycolmap.Track(), np.zeros(3, np.uint8))
    return rec, wall, cams


def centres(rec):
    ims = sorted((rec.images[i] for i in rec.reg_image_ids()), key=lambda im: im.name)
    return np.array([im.projection_center() for im in ims])


def test_global_scale_is_known_over_fitted():
    rec, _, _ = drifted_model(0.0)
    info = measure_scale(rec, "round", 0.015, CONF)
    assert info["scale"] == pytest.approx(0.01, rel=2e-3)
    assert info["spread"] < 0.01


def test_local_scale_undoes_a_drift():
    rec, wall, cams = drifted_model(0.2)  # 20 % larger at the far end
    info = measure_scale(rec, "round", 0.015, CONF)
    assert info["spread"] > 0.03
    s_k, k = local_scales(info, CONF.smooth_sections)
    assert k[0] > 1.1 * k[-1]  # it sees the drift
    rescale_along_path(rec, Path3.through(np.array(info["path_points_model_units"])), s_k, k)
    est = centres(rec)
    # Along the path, spacing is metric again: 0.25 m of travel, evenly spaced frames.
    steps = np.linalg.norm(np.diff(est, axis=0), axis=1)
    assert steps.sum() == pytest.approx(0.25, rel=0.02)
    assert steps.std() / steps.mean() < 0.05
    pts = np.array([p.xyz for p in rec.points3D.values()])
    near = np.abs(pts[:, 0] - est[30, 0]) < 0.01
    radius = np.hypot(pts[near, 1] - est[30, 1], pts[near, 2] - est[30, 2] - 0.002)
    assert np.median(radius) == pytest.approx(0.0075, rel=0.05)


def test_the_laser_size_is_the_median_of_the_usable_rings(tmp_path):
    import numpy as np
    import pytest

    from formats.errors import InputError
    from pipeline.scale import laser_ring_diameter

    path = tmp_path / "profiles_cam.npz"
    np.savez(
        path,
        usable=np.array([True, True, False, True]),
        diameter_plane=np.array([0.0801, 0.0799, 0.05, np.nan]),
    )
    size, source = laser_ring_diameter(path)
    assert size == pytest.approx(0.08) and "2" in source
    np.savez(path, usable=np.zeros(2, bool), diameter_plane=np.zeros(2))
    with pytest.raises(InputError, match="no usable laser ring"):
        laser_ring_diameter(path)
    with pytest.raises(InputError, match="needs the laser rings"):
        laser_ring_diameter(None)


def box_model(width: float, height: float):
    """A straight width × height duct 0.3 m long along x, at 100 model units per metre."""
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 0.3, 20000)
    t = rng.uniform(0, 2 * (width + height), len(x))  # arc length round the section
    y = np.where(t < width, t - width / 2, np.where(t < width + height, width / 2, 0.0))
    z = np.where(t < width, -height / 2, np.where(t < width + height, t - width - height / 2, 0.0))
    rest = t >= width + height
    u = t[rest] - width - height
    y[rest] = np.where(u < width, width / 2 - u, -width / 2)
    z[rest] = np.where(u < width, height / 2, height / 2 - (u - width))
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera(
        model="PINHOLE", width=100, height=100, params=[50, 50, 50, 50], camera_id=1
    )
    rec.add_camera_with_trivial_rig(cam)
    for i, cx in enumerate(np.linspace(0.0, 0.25, 60)):
        image = pycolmap.Image(name=f"{i:06d}.png", camera_id=1, image_id=i + 1)
        c = np.array([[100 * cx], [0.0], [-0.2]])
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(np.hstack([np.eye(3), -c])))
    for p in np.stack([x, y, z], 1) * 100:
        rec.add_point3D(p, pycolmap.Track(), np.zeros(3, np.uint8))
    return rec


def test_a_non_square_duct_is_scaled_by_its_known_shape():
    rec = box_model(0.030, 0.020)
    info = measure_scale(rec, "box", 0.030, CONF, aspect=2 / 3)
    assert info["scale"] == pytest.approx(0.01, rel=0.01)
    square = measure_scale(box_model(0.030, 0.020), "box", 0.030, CONF)  # the old fit
    assert abs(square["scale"] - 0.01) > 0.1 * 0.01
