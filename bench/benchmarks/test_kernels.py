"""Hot kernels (pytest-benchmark): reprojection through the camera models, point-to-mesh
distance, stitching and strip matching. `bash scripts/perf.sh` saves each run as JSON and
compares it with the previous saved one."""

from __future__ import annotations

import numpy as np
import pytest

from bench.metrics.surface import point_to_mesh
from pipeline.stitch import Blender, luminance, normalised_strip, pair_offset
from sim.camera_models import CameraModel, pixel_rays, project, unproject

FISHEYE = CameraModel("OPENCV_FISHEYE", 640, 480, (260.0, 260.0, 320.0, 240.0, 0.02, -0.01, 0, 0))
EQUIRECT = CameraModel("EQUIRECTANGULAR", 1024, 512, (1024.0, 512.0))


@pytest.mark.parametrize("cam", [FISHEYE, EQUIRECT], ids=["fisheye-640x480", "equirect-1024x512"])
def test_reprojection_round_trip(benchmark, cam):
    """Unproject every pixel to a ray and project it back (the sensor's and DIBR's kernel)."""
    v, u = np.mgrid[0 : cam.height, 0 : cam.width] + 0.5
    u, v = u.ravel(), v.ravel()

    def run():
        x, y, z = unproject(cam, u, v)[:3]
        return project(cam, x, y, z)

    pu, pv = benchmark(run)[:2]
    ok = np.isfinite(pu)
    assert np.abs(pu[ok] - u[ok]).max() < 1e-3  # the kernel measured is the right one
    benchmark.extra_info["pixels"] = cam.width * cam.height


def test_point_to_mesh_distance(benchmark):
    """200k points against a 15 mm pipe wall of 128 × 2000 quads (scoring a mesh)."""
    n_a, n_s, r = 128, 2000, 0.0075
    a = np.linspace(0, 2 * np.pi, n_a, endpoint=False)
    s = np.linspace(0, 0.75, n_s)
    verts = np.stack(
        [np.repeat(s, n_a), r * np.tile(np.cos(a), n_s), r * np.tile(np.sin(a), n_s)], 1
    )
    i, j = np.meshgrid(np.arange(n_s - 1), np.arange(n_a), indexing="ij")
    p00, p01 = i * n_a + j, i * n_a + (j + 1) % n_a
    p10, p11 = p00 + n_a, p01 + n_a
    tris = np.concatenate([np.stack([p00, p10, p11], -1), np.stack([p00, p11, p01], -1)])
    rng = np.random.default_rng(0)
    ang, along = rng.uniform(0, 2 * np.pi, 200_000), rng.uniform(0, 0.75, 200_000)
    pts = np.stack([along, 0.0085 * np.cos(ang), 0.0085 * np.sin(ang)], 1)  # 1 mm outside
    d = benchmark(point_to_mesh, pts, verts, tris.reshape(-1, 3))
    assert np.median(d) == pytest.approx(0.001, abs=2e-5)


@pytest.fixture(scope="module")
def strips():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 255, (40, 900, 471, 3), dtype=np.uint8)
    alpha = np.full((40, 900, 471, 1), 200, np.uint8)
    return np.concatenate([rgb, alpha], -1)


def test_blending_strips(benchmark, strips):
    """Weighted blending of 40 copper-sized strips (900 × 471 px) into a panorama."""

    def run():
        blender = Blender(900 + 22 * 39, 471)
        for k, strip in enumerate(strips):
            blender.add(22 * k, strip, 1.0)
        return blender.result(0.02)

    pano, covered = benchmark(run)
    assert covered.all()


def test_strip_matching(benchmark, strips):
    """Normalising two strips and matching their overlap (the stitch stage's alignment)."""

    import cv2

    a = strips[0].copy()
    a[..., :3] = cv2.GaussianBlur(a[..., :3], (0, 0), 2.0)  # texture, not pixel noise
    b = np.ascontiguousarray(np.roll(a, -44, axis=0))  # the wall 44 rows further on

    def run():
        na = (0, normalised_strip(luminance(a), a[..., 3], 20.0))
        nb = (44, normalised_strip(luminance(b), b[..., 3], 20.0))
        return pair_offset(na, nb, 20)

    dr, dc, score = benchmark(run)
    assert abs(dr) < 0.2 and abs(dc) < 0.2 and score > 0.9


def test_pixel_rays(benchmark):
    benchmark(pixel_rays, FISHEYE)
