"""Render throughput of our COLMAP sensors against Mitsuba's built-in perspective camera.

Equirectangular 1024×512 (brick-well) and fisheye 640×480 (copper-15mm) at 16 spp; the
same scene rendered through the built-in perspective sensor with the same pixel count
and spp gives the ratio (ours / built-in: 1.0 = as fast).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

CASES = {
    "equirect-1024x512": ("brick-well", (1024, 512)),
    "fisheye-640x480": ("copper-15mm", (640, 480)),
}
SPP = 16
FRAME = 20


def _perspective(width: int, height: int) -> dict:
    return {
        "type": "perspective",
        "fov": 90.0,
        "fov_axis": "x",
        "film": {"type": "hdrfilm", "width": width, "height": height, "rfilter": {"type": "box"}},
        "sampler": {"type": "multijitter", "sample_count": SPP},
    }


@pytest.fixture(scope="module")
def models():
    from sim.scene import build_scene_model
    from sim.spec import load_spec
    from sim.variant import select_variant

    select_variant()
    out = {}
    for case, (preset, resolution) in CASES.items():
        spec = load_spec(preset, resolution=resolution, spp=SPP, frames=FRAME + 1)
        out[case] = build_scene_model(spec)
    return out


@pytest.mark.parametrize("sensor", ["ours", "builtin-perspective"])
@pytest.mark.parametrize("case", list(CASES))
def test_render_throughput(benchmark, per_second, models, case, sensor):
    from sim.mitsuba_scene import MitsubaScene
    from sim.motion import frame_times

    model = models[case]
    cam = model.camera
    custom = None if sensor == "ours" else _perspective(cam.width, cam.height)
    scene = MitsubaScene(model, sensor=custom)
    t = frame_times(model.spec)[FRAME]
    pose = model.trajectory.world_from_cam(np.array([t]))[0]
    scene.set_frame(pose, pose, pose, float(model.trajectory.s(t)))
    scene.render(0)  # compile once, outside the timing
    image = benchmark.pedantic(scene.render, args=(1,), rounds=5, iterations=1)
    assert image.shape == (cam.height, cam.width, 3) and math.isfinite(float(image.mean()))
    samples = cam.width * cam.height * SPP
    benchmark.extra_info.update(pixels=cam.width * cam.height, spp=SPP)
    per_second("msamples_per_s", samples / 1e6)
    benchmark.extra_info["ratio"] = f"{case}: time ours / built-in perspective"
    benchmark.extra_info["role"] = "numerator" if sensor == "ours" else "denominator"
