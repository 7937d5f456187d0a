"""Unwrap + stitch throughput: 640×480 fisheye frames into a 0.1 mm/px panorama of a 15 mm
pipe, 90 mm ahead of each camera (the copper preset's geometry). The frames already carry
their weight (as the stage builds them once per frame); file I/O is not timed."""

from __future__ import annotations

import math

import numpy as np
import pycolmap
import pytest

from pipeline.pipe_model import PipeModel
from pipeline.stitch import Blender
from pipeline.strips import image_weight, strip_rows, unwrap_frame, unwrap_maps, with_weight

R, PX, AHEAD, FRAMES = 0.0075, 10_000.0, 0.09, 40


@pytest.fixture(scope="module")
def setup():
    f = 240 / math.radians(60)
    camera = pycolmap.Camera(
        model="OPENCV_FISHEYE",
        width=640,
        height=480,
        params=[f, f, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0],
    )
    rng = np.random.default_rng(0)
    weight = image_weight(camera, None)
    frames = [
        with_weight(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), weight) for _ in range(4)
    ]
    poses = []
    for k in range(FRAMES):
        pose = np.eye(4)
        pose[:3, :3] = np.stack([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]], 1)
        pose[:3, 3] = [0.005 + k * 0.0035, 0.0, -0.0015]
        poses.append(pose)
    model = PipeModel.straight(poses[-1][0, 3] + 2 * AHEAD, R, 0.00075)
    return camera, frames, poses, model


def test_unwrap_and_stitch_throughput(benchmark, setup, per_second):
    camera, frames, poses, model = setup
    width = int(round(2 * math.pi * R * PX))

    def run():
        blender = Blender(int(model.length * PX) + 1, width)
        for k, pose in enumerate(poses):
            rows = strip_rows(pose[0, 3], 0.0, AHEAD, PX)
            mx, my = unwrap_maps(model, camera, np.linalg.inv(pose)[:3], rows, width, PX, 4)
            blender.add(rows[0], unwrap_frame(frames[k % len(frames)], mx, my))
        return blender.result(0.02)

    pano, covered = benchmark.pedantic(run, rounds=3, iterations=1)
    assert covered.mean() > 0.5
    benchmark.extra_info["frames"] = FRAMES
    per_second("frames_per_s", FRAMES)
    benchmark.extra_info["strip_px"] = int(AHEAD * PX) * width
