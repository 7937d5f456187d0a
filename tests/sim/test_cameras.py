"""The Mitsuba sensors implement COLMAP's camera models: agreement with pycolmap < 0.1 px."""

from __future__ import annotations

import math

import numpy as np
import pycolmap
import pytest

from sim.camera_models import CameraModel, DualFisheye, project, unproject
from sim.motion import so3_exp

CAMERAS = [
    CameraModel("PINHOLE", 320, 240, (300.0, 310.0, 161.3, 118.7)),
    CameraModel(
        "OPENCV_FISHEYE",
        480,
        480,
        (150.0, 152.0, 241.0, 239.0, 0.02, -0.01, 0.003, -0.0005),
        math.radians(100),
    ),
    CameraModel("EQUIRECTANGULAR", 512, 256, (512.0, 256.0)),
]


def colmap(cam: CameraModel) -> pycolmap.Camera:
    return pycolmap.Camera(
        model=cam.model, width=cam.width, height=cam.height, params=list(cam.params)
    )


def random_pose(rng: np.random.Generator) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = so3_exp(rng.normal(size=3))
    pose[:3, 3] = rng.normal(size=3)
    return pose


@pytest.mark.parametrize("cam", CAMERAS, ids=lambda c: c.model)
def test_numpy_model_matches_pycolmap(cam):
    rng = np.random.default_rng(1)
    u, v = rng.uniform(0, cam.width, 5000), rng.uniform(0, cam.height, 5000)
    x, y, z, valid = unproject(cam, u, v)
    uv = colmap(cam).img_from_cam(np.stack([x, y, z], 1))
    ok = np.isfinite(uv[:, 0]) & np.broadcast_to(valid, u.shape)
    assert ok.mean() > 0.5
    assert np.abs(uv[ok] - np.stack([u, v], 1)[ok]).max() < 1e-4
    # And our own projection inverts our unprojection, also beyond pycolmap's 90°.
    pu, pv = project(cam, x, y, z)
    valid = np.broadcast_to(valid, u.shape)
    assert np.abs(pu - u)[valid].max() < 1e-6 and np.abs(pv - v)[valid].max() < 1e-6


def test_fisheye_extends_past_90_degrees():
    f = 480 / 2 / math.radians(100)
    cam = CameraModel("OPENCV_FISHEYE", 480, 480, (f, f, 240, 240, 0, 0, 0, 0), math.radians(100))
    theta = math.radians(99)
    u, v = project(cam, math.sin(theta), 0.0, math.cos(theta))
    assert u == pytest.approx(240 + f * theta) and v == pytest.approx(240)
    x, y, z, valid = unproject(cam, np.array([u]), np.array([v]))
    assert valid[0] and z[0] == pytest.approx(math.cos(theta), abs=1e-9)


def sensor_rays(cam: CameraModel, stitch: DualFisheye | None, seed: int, n: int) -> tuple:
    """The sensor plugin at a random pose, sampled at n random film positions:
    (world_from_cam, u, v, rays, weights)."""
    import mitsuba as mi

    from sim.sensors import register, set_pose

    scene = mi.load_dict(
        {
            "type": "scene",
            "sensor": {
                "type": register(cam, stitch),
                "shutter_open": 0.0,
                "shutter_close": 1.0,
                "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height},
            },
        }
    )
    params = mi.traverse(scene)
    rng = np.random.default_rng(seed)
    pose = random_pose(rng)
    set_pose(params, "sensor", pose, pose)
    params.update()
    u, v = rng.uniform(0, cam.width, n), rng.uniform(0, cam.height, n)
    ray, weight = scene.sensors()[0].sample_ray(
        mi.Float(0.5), mi.Float(0.5), mi.Point2f(u / cam.width, v / cam.height), mi.Point2f(0.5)
    )
    return pose, u, v, ray, weight


@pytest.mark.parametrize("cam", CAMERAS, ids=lambda c: c.model)
def test_mitsuba_sensor_rays_match_pycolmap(variant, cam):
    pose, u, v, ray, weight = sensor_rays(cam, None, seed=2, n=3000)
    d_world = np.array(ray.d).reshape(3, -1).T
    origin = np.array(ray.o).reshape(3, -1).T
    d_cam = d_world @ pose[:3, :3]
    uv = colmap(cam).img_from_cam(d_cam)
    ok = np.isfinite(uv[:, 0]) & (np.array(weight).reshape(3, -1)[0] > 0)
    assert ok.mean() > 0.5
    err = np.hypot(uv[ok, 0] - u[ok], uv[ok, 1] - v[ok])
    assert err.max() < 0.1
    assert np.abs(origin - pose[:3, 3]).max() < 1e-6


@pytest.mark.parametrize("cam", CAMERAS, ids=lambda c: c.model)
def test_rendered_point_lands_where_pycolmap_projects_it(variant, cam):
    """A small glowing sphere in front of the camera is imaged at its pycolmap projection."""
    import mitsuba as mi

    from sim.sensors import register, set_pose

    rng = np.random.default_rng(3)
    pose = random_pose(rng)
    # A point well off axis, 1 m away, in a direction the camera sees.
    off_axis = math.radians(15 if cam.model == "PINHOLE" else 40)
    d = np.array([math.sin(off_axis) * 0.6, math.sin(off_axis) * 0.8, math.cos(off_axis)])
    point_world = pose[:3, :3] @ d + pose[:3, 3]
    radius = 1.5 * 1.0 / (cam.params[0] if cam.model != "EQUIRECTANGULAR" else cam.width / 6.28)
    plugin = register(cam)
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "direct"},
            "sensor": {
                "type": plugin,
                "shutter_open": 0.0,
                "shutter_close": 1.0,
                "film": {
                    "type": "hdrfilm",
                    "width": cam.width,
                    "height": cam.height,
                    "rfilter": {"type": "box"},
                },
                "sampler": {"type": "independent", "sample_count": 64},
            },
            "ball": {
                "type": "sphere",
                "center": point_world.tolist(),
                "radius": radius,
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 1.0}},
            },
        }
    )
    params = mi.traverse(scene)
    set_pose(params, "sensor", pose, pose)
    params.update()
    img = np.array(mi.render(scene, params, spp=64))[..., 0]
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width] + 0.5
    centroid = np.array([(img * uu).sum(), (img * vv).sum()]) / img.sum()
    expected = colmap(cam).img_from_cam(d[None])[0]
    assert np.hypot(*(centroid - expected)) < 0.1


def test_the_sensor_asks_the_multijitter_sampler_for_the_count_it_takes(variant):
    """Mitsuba's multijitter rounds a sample count up to a grid (32 → 35) and warns once
    per frame; the sensor asks for that count itself."""
    import mitsuba as mi

    from sim.mitsuba_scene import SAMPLER, jittered_count

    for spp in (1, 2, 4, 7, 16, 32, 50):
        taken = mi.load_dict({"type": SAMPLER, "sample_count": jittered_count(spp)})
        assert taken.sample_count() == jittered_count(spp) >= spp
    assert jittered_count(32) == 35 and jittered_count(36) == 36


STITCHED = DualFisheye(baseline=0.04, distance=1.0, blend=math.radians(10))


def test_a_stitched_panorama_is_exact_at_the_stitch_distance_and_off_elsewhere():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    front = d[:, 2] >= 0
    oz, (x, y, z) = STITCHED.ray(d[:, 0], d[:, 1], d[:, 2], front)
    seen = np.stack([x, y, z], 1)
    # Every ray from its lens passes through the point the stitcher assumed.
    lens = np.stack([0 * oz, 0 * oz, oz], 1)
    assert np.allclose(lens + seen, d * STITCHED.distance)
    assert np.allclose(np.abs(oz), 0.02) and np.array_equal(oz > 0, front)
    # A point 0.2 m away at the seam: each lens sees it off by b/2 (1/r - 1/D), opposite ways.
    seam = np.array([[1.0, 0.0, 0.0]])
    offs = []
    for is_front in (True, False):
        oz, ray = STITCHED.ray(*seam.T, np.array([is_front]))
        true_dir = seam[0] * 0.2 - np.array([0, 0, oz[0]])
        cos = np.dot(np.ravel(ray), true_dir) / np.linalg.norm(ray) / np.linalg.norm(true_dir)
        offs.append(math.acos(min(1.0, cos)))
    assert offs == pytest.approx([0.02 * (1 / 0.2 - 1.0)] * 2, rel=0.05)


def test_the_lenses_cross_fade_across_the_blend_band():
    z = np.linspace(-1, 1, 2001)
    w = STITCHED.front_weight(z)
    half = math.sin(STITCHED.blend / 2)
    assert np.all(np.diff(w) >= 0) and w[1000] == pytest.approx(0.5)
    assert np.all(w[z >= half] == 1) and np.all(w[z <= -half] == 0)
    hard = DualFisheye(0.04, 1.0, 0.0).front_weight(z)
    assert set(np.unique(hard)) == {0.0, 1.0}


def test_the_stitched_sensor_looks_from_the_lens_that_shows_each_direction(variant):
    cam = CAMERAS[2]
    pose, u, v, ray, _ = sensor_rays(cam, STITCHED, seed=6, n=20000)
    origin = (np.array(ray.o).reshape(3, -1).T - pose[:3, 3]) @ pose[:3, :3]
    d = np.array(ray.d).reshape(3, -1).T @ pose[:3, :3]
    ideal = np.stack(unproject(cam, u, v)[:3], 1)
    # Each ray starts on a lens and passes through the stitcher's point along the pixel.
    assert np.allclose(origin[:, :2], 0, atol=1e-5)
    assert np.allclose(np.abs(origin[:, 2]), 0.02, atol=1e-5)
    t = ((ideal * STITCHED.distance - origin) * d).sum(1)
    assert np.allclose(origin + t[:, None] * d, ideal * STITCHED.distance, atol=1e-4)
    # Outside the band the lens is the one facing the direction; inside it, a fair mix.
    half = math.sin(STITCHED.blend / 2)
    front = origin[:, 2] > 0
    assert np.all(front[ideal[:, 2] > half]) and not np.any(front[ideal[:, 2] < -half])
    band = np.abs(ideal[:, 2]) < half
    expected = STITCHED.front_weight(ideal[band, 2]).mean()
    assert front[band].mean() == pytest.approx(expected, abs=0.05)
