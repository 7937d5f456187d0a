"""Laser ring extraction + triangulation throughput (issue 11: ≥ 100 frames/s of 640×480):
002's probe geometry (190° fisheye, laser plane 20 mm ahead, 80 mm pipe), 1440 scan
lines sampled every 0.5 px in the band of the nominal geometry, a Gaussian red stripe on
an LED-lit textured background. One thread, and two (the stage's pool); no video
decoding or file I/O timed."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pycolmap
import pytest

from formats.laser import Laser
from pipeline.laser_geometry import extract_ring, project_points, scan_for, triangulate

FRAMES = 16


@pytest.fixture(scope="module")
def setup():
    f = 240 / math.radians(95)
    cam = pycolmap.Camera(
        model="OPENCV_FISHEYE", width=640, height=480, params=[f, f, 320, 240, 0, 0, 0, 0]
    )
    laser = Laser(baseline_m=0.02)
    scan = scan_for(cam, laser, 0.04, 1440, 0.5, (0.75, 1.3), 3.0)
    rng = np.random.default_rng(0)
    psi = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    frames = []
    for k in range(4):
        ring = np.column_stack([0.04 * np.cos(psi) + 0.001 * k, 0.04 * np.sin(psi), 0.02 + 0 * psi])
        pix = project_points(cam, ring) - [320, 240]
        ang, rad = np.mod(np.arctan2(pix[:, 1], pix[:, 0]), 2 * np.pi), np.hypot(*pix.T)
        o = np.argsort(ang)
        v, u = np.mgrid[0:480, 0:640] + 0.5
        r, phi = np.hypot(u - 320, v - 240), np.mod(np.arctan2(v - 240, u - 320), 2 * np.pi)
        rc = np.interp(phi, ang[o], rad[o], period=2 * np.pi)
        bg = 60 + cv2.GaussianBlur(rng.normal(0, 30, (480, 640)), (0, 0), 1.5)
        img = np.repeat(bg[..., None], 3, 2)
        img[..., 0] += 120 * np.exp(-((r - rc) ** 2) / 2)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return cam, laser, scan, frames


def one(cam, laser, scan, image):
    radius = extract_ring(image, scan)
    ok = np.isfinite(radius)
    return triangulate(cam, laser, scan.pixels(radius)[ok])


@pytest.mark.parametrize("threads", [1, 2])
def test_ring_extraction_and_triangulation_throughput(benchmark, setup, per_second, threads):
    cam, laser, scan, frames = setup

    def run():
        with ThreadPoolExecutor(threads) as pool:
            jobs = [pool.submit(one, cam, laser, scan, frames[k % 4]) for k in range(FRAMES)]
            return [j.result() for j in jobs]

    out = benchmark.pedantic(run, rounds=5, iterations=1)
    assert all(len(p) > 1400 for p in out)
    benchmark.extra_info["frames"] = FRAMES
    benchmark.extra_info["threads"] = threads
    per_second("frames_per_s", FRAMES)
