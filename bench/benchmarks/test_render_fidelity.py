"""Render throughput at equal error: brick-well at 960×480 against a 256-spp reference.

Samples per second alone would reward any shortcut, so each setting is scored as well:
- the RMSE of its frame against the reference, in 8-bit sRGB levels of the frame the
  camera would record before its own noise (the reference's metered exposure);
- SIFT repeatability between consecutive frames as the camera records them (with its
  noise): the share of keypoints of frame k found again within 2 px of where the truth
  depth and poses put them in frame k+1, and the ratio-test matches that land within
  3 px of it ("correct matches").

`equal_error_msamples_per_s` is the throughput at equal error: the spp that today's
setting (4 spp, no denoiser) would need to reach this setting's RMSE, which falls as
1/√spp (measured 18.3/11.2/7.1/4.7/3.2 levels at 1-16 spp), times the pixels, over this
setting's time per frame. Run before and after a change in one session (bash
scripts/perf.sh -k render_fidelity); docs/simulator.md keeps the figures.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.spec import NO_ROULETTE

SIZE = (960, 480)
REFERENCE_SPP = 256
FRAME = 5
# (denoise, spp, rr_depth): the presets' Russian roulette from the first bounce, and
# without it (NO_ROULETTE) as the presets rendered before 2026-12-25; the reference
# has none.
SETTINGS = {
    "raw-4spp": ("none", 4, NO_ROULETTE),
    "oidn-1spp": ("oidn", 1, 1),
    "oidn-2spp-no-roulette": ("oidn", 2, NO_ROULETTE),
    "oidn-2spp": ("oidn", 2, 1),
}


def _scene(denoise: str, spp: int, rr_depth: int = NO_ROULETTE):
    from sim.mitsuba_scene import MitsubaScene
    from sim.scene import build_scene_model
    from sim.spec import load_spec
    from sim.variant import select_variant

    select_variant()
    # Always named: the preset itself denoises, so leaving it out for "none" had made the
    # 256-spp reference and the raw setting denoised frames too.
    changes = {"render.denoise": denoise, "render.rr_depth": rr_depth}
    spec = load_spec("brick-well", resolution=SIZE, spp=spp, frames=FRAME + 3, changes=changes)
    return MitsubaScene(build_scene_model(spec))


def _set(scene, k: int) -> np.ndarray:
    from sim.motion import frame_times

    model = scene.model
    t = frame_times(model.spec)[k]
    pose = model.trajectory.world_from_cam(np.array([t]))[0]
    scene.set_frame(pose, pose, pose, float(model.trajectory.s(t)))
    return pose


def _display(scene, radiance: np.ndarray, factor: float) -> np.ndarray:
    """The frame in 8-bit sRGB levels (float), before the sensor's noise."""
    from sim.imaging import srgb_encode, vignetting_map

    cam = scene.model.spec.probe.camera
    vig = vignetting_map(scene.model.camera, cam.vignetting)[..., None]
    return srgb_encode(np.clip(radiance * (cam.shutter * cam.gain) * vig * factor, 0, 1)) * 255


@pytest.fixture(scope="module")
def reference():
    from sim.camera_models import pixel_rays
    from sim.imaging import metered_factor, metering_weights, vignetting_map

    scene = _scene("none", REFERENCE_SPP)
    _set(scene, FRAME)
    radiance = scene.render(12345)
    cam, model = scene.model.spec.probe.camera, scene.model.camera
    _, valid = pixel_rays(model)
    at_unit = radiance * (cam.shutter * cam.gain) * vignetting_map(model, cam.vignetting)[..., None]
    factor = metered_factor(at_unit, metering_weights(model) * valid, cam.ae_target)
    ref = _display(scene, radiance, factor)
    today = _scene(*SETTINGS["raw-4spp"])
    _set(today, FRAME)
    return ref, factor, valid, _rmse(_display(today, today.render(1), factor), ref, valid)


def _rmse(frame: np.ndarray, ref: np.ndarray, valid: np.ndarray) -> float:
    return float(np.sqrt(np.mean((frame - ref)[valid] ** 2)))


def _recorded(scene, k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame k as the camera records it (noise, 8 bit) and its pose."""
    from sim.camera_models import pixel_rays
    from sim.imaging import metered_factor, metering_weights, vignetting_map
    from sim.render import sensor_image
    from sim.seeding import stream

    pose = _set(scene, k)
    cam, model = scene.model.spec.probe.camera, scene.model.camera
    _, valid = pixel_rays(model)
    radiance = scene.render(seed)
    at_unit = radiance * (cam.shutter * cam.gain) * vignetting_map(model, cam.vignetting)[..., None]
    factor = metered_factor(at_unit, metering_weights(model) * valid, cam.ae_target)
    return sensor_image(at_unit, factor, cam, valid, stream(seed, "noise", k)), pose


def sift_repeatability(scene, k: int, seed: int) -> tuple[float, int]:
    """(repeatability, correct matches) of SIFT between frames k and k + 1."""
    import cv2

    from sim.camera_models import pixel_rays, project, unproject

    model = scene.model.camera
    _, valid = pixel_rays(model)
    mask = valid.astype(np.uint8) * 255
    sift = cv2.SIFT_create()
    (a, pose_a), (b, pose_b) = _recorded(scene, k, seed), _recorded(scene, k + 1, seed)
    depth = scene.depth(pose_a)
    ka, da = sift.detectAndCompute(cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), mask)
    kb, db = sift.detectAndCompute(cv2.cvtColor(b, cv2.COLOR_RGB2GRAY), mask)
    pa = np.array([p.pt for p in ka]).reshape(-1, 2)
    pb = np.array([p.pt for p in kb]).reshape(-1, 2)
    # OpenCV pixel (0 at the first centre) → COLMAP (0.5) → ray × truth depth → frame b.
    x, y, z, _ = unproject(model, pa[:, 0] + 0.5, pa[:, 1] + 0.5)
    rows = np.clip(pa[:, 1].astype(int), 0, model.height - 1)
    cols = np.clip(pa[:, 0].astype(int), 0, model.width - 1)
    t = depth[rows, cols]
    world = np.stack([x, y, z], -1) * t[:, None] @ pose_a[:3, :3].T + pose_a[:3, 3]
    cam_b = (world - pose_b[:3, 3]) @ pose_b[:3, :3]
    u, v = project(model, *cam_b.T)
    expected = np.stack([u - 0.5, v - 0.5], -1)
    seen = np.isfinite(t)
    nearest = np.linalg.norm(expected[:, None] - pb[None], axis=2).min(axis=1)
    pairs = cv2.BFMatcher().knnMatch(da, db, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    correct = sum(np.linalg.norm(expected[m.queryIdx] - pb[m.trainIdx]) < 3.0 for m in good)
    return float(np.mean(nearest[seen] < 2.0)), int(correct)


@pytest.mark.slow
@pytest.mark.parametrize("setting", list(SETTINGS))
def test_render_fidelity(benchmark, reference, setting):
    ref, factor, valid, today_rmse = reference
    denoise, spp, rr_depth = SETTINGS[setting]
    scene = _scene(denoise, spp, rr_depth)
    _set(scene, FRAME)
    scene.render(0)  # compile once, outside the timing
    radiance = benchmark.pedantic(scene.render, args=(1,), rounds=3, iterations=1)
    rmse = _rmse(_display(scene, radiance, factor), ref, valid)
    repeatability, correct = sift_repeatability(scene, FRAME, seed=2)
    benchmark.extra_info.update(spp=spp, denoise=denoise, rr_depth=rr_depth, rmse_8bit=rmse)
    benchmark.extra_info.update(sift_repeatability=repeatability, sift_correct=correct)
    if benchmark.stats is not None:
        seconds = benchmark.stats.stats.mean
        pixels = SIZE[0] * SIZE[1]
        benchmark.extra_info["msamples_per_s"] = pixels * spp / seconds / 1e6
        benchmark.extra_info["seconds_per_frame"] = seconds
        # The spp today's setting would need for this error (RMSE ∝ 1/√spp).
        equal_spp = SETTINGS["raw-4spp"][1] * (today_rmse / rmse) ** 2
        benchmark.extra_info["equal_error_msamples_per_s"] = pixels * equal_spp / seconds / 1e6
    assert np.isfinite(rmse) and 0 <= repeatability <= 1
