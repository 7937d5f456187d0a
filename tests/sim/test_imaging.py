"""Image formation: vignetting, auto-exposure, noise statistics, sRGB."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.camera_models import CameraModel
from sim.imaging import (
    AutoExposure,
    expose,
    metered_factor,
    srgb_decode,
    srgb_encode,
    to_uint8,
    vignetting_map,
)


def test_vignetting_falls_to_its_strength_at_the_image_circle():
    f = 100 / math.radians(60)
    cam = CameraModel("OPENCV_FISHEYE", 200, 200, (f, f, 100, 100, 0, 0, 0, 0), math.radians(60))
    v = vignetting_map(cam, 0.4)
    assert v[100, 100] == pytest.approx(1.0, abs=1e-3)
    assert v[100, 0] == pytest.approx(0.6, abs=0.01)  # the edge of the image circle
    equirect = vignetting_map(CameraModel("EQUIRECTANGULAR", 64, 32, (64.0, 32.0)), 0.5)
    # Darkest on the stitch line (longitude ±90°), brightest on the lens axes.
    assert equirect[16, 16] == pytest.approx(0.5, abs=0.04) and equirect[16, 32] > 0.99


def test_metering_hits_the_target_and_respects_saturation():
    rng = np.random.default_rng(0)
    signal = rng.uniform(0, 1, (64, 64, 3)).astype(np.float32) * 1e-3
    signal[:8] = 10.0  # a saturated strip counts as 1, not 10 000
    mask = np.ones((64, 64), np.float32)
    a = metered_factor(signal, mask, 0.18)
    luma = signal.reshape(-1, 3) @ np.array([0.2126, 0.7152, 0.0722])
    assert np.minimum(a * luma, 1).mean() == pytest.approx(0.18, rel=1e-3)
    # Centre-weighted: a bright centre lowers the factor more than a bright border.
    weights = 1.0 - np.hypot(*np.mgrid[-1:1:64j, -1:1:64j]) ** 2 / 2
    centre, border = np.full_like(signal, 0.01), np.full_like(signal, 0.01)
    centre[24:40, 24:40] = 0.2
    border[:8] = 0.2
    assert metered_factor(centre, weights, 0.18) < metered_factor(border, weights, 0.18)


def _bisected_factor(luma: np.ndarray, w: np.ndarray, target: float) -> float:
    lo, hi = 1e-9, 1e9
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if np.minimum(mid * luma, 1) @ w < target else (lo, mid)
    return math.sqrt(lo * hi)


@pytest.mark.parametrize("clipped_share", [0.0, 0.05, 0.5])
def test_the_exact_metering_equals_a_bisection_of_the_clipped_mean(clipped_share):
    rng = np.random.default_rng(3)
    signal = rng.lognormal(-6, 1.5, (40, 50, 3)).astype(np.float32)
    bright = rng.random((40, 50)) < clipped_share
    signal[bright] *= 1e4  # these saturate at any factor near the answer
    signal[:2] = 0  # black rows count with their weight
    weights = rng.uniform(0.1, 1, (40, 50)).astype(np.float32)
    weights[5:9] = 0  # outside the image: not metered
    keep = weights > 0
    luma = (signal[keep] @ np.array([0.2126, 0.7152, 0.0722], np.float32)).astype(np.float64)
    w = weights[keep].astype(np.float64)
    w /= w.sum()
    target = 0.18 if clipped_share < 0.5 else 0.6
    a = metered_factor(signal, weights, target)
    assert a == pytest.approx(_bisected_factor(luma, w, target), rel=1e-9)
    assert np.minimum(a * luma, 1) @ w == pytest.approx(target, rel=1e-9)


def test_metering_a_scene_too_dark_for_the_target_gives_the_largest_factor():
    signal = np.zeros((8, 8, 3), np.float32)
    signal[0, 0] = 1e-3  # one lit pixel of 64: even clipped it averages 1/64 < 0.18
    a = metered_factor(signal, np.ones((8, 8), np.float32), 0.18)
    assert a == pytest.approx(1e6 / (1e-3 / 64), rel=1e-6)


def test_auto_exposure_moves_with_its_time_constant():
    ae = AutoExposure(target=0.18, time_constant=1.0)
    mask = np.ones((8, 8), np.float32)
    dim = np.full((8, 8, 3), 0.018, np.float32)
    assert ae.update(dim, mask, 0.1) == pytest.approx(10.0, rel=1e-3)  # starts converged
    bright = dim * 10
    factor = ae.update(bright, mask, 1.0)  # one time constant later: 63 % of the way (log)
    assert math.log(factor) == pytest.approx(math.log(10) * math.exp(-1), rel=1e-3)


def test_shot_noise_has_poisson_statistics():
    rng = np.random.default_rng(1)
    signal = np.full((200, 200, 3), 0.1, np.float32)
    out = expose(signal, factor=1.0, noise=True, full_well=1000, read_noise=0.0, rng=rng)
    electrons = out * 1000
    assert electrons.mean() == pytest.approx(100, rel=0.01)
    assert electrons.var() == pytest.approx(100, rel=0.05)
    # Gain above 1 amplifies the same noise: relative noise grows by sqrt(factor).
    dark = expose(signal / 16, factor=16.0, noise=True, full_well=1000, read_noise=0.0, rng=rng)
    assert dark.mean() == pytest.approx(0.1, rel=0.02)
    assert dark.std() / dark.mean() == pytest.approx(4 * out.std() / out.mean(), rel=0.1)


def test_noise_switch_and_srgb():
    signal = np.full((4, 4, 3), 0.25, np.float32)
    clean = expose(
        signal, factor=2.0, noise=False, full_well=1e4, read_noise=3, rng=np.random.default_rng(0)
    )
    assert np.allclose(clean, 0.5)
    x = np.linspace(0, 1, 101)
    assert np.allclose(srgb_decode(srgb_encode(x)), x, atol=1e-6)
    assert to_uint8(np.array([0.0, 0.2176, 1.0])).tolist() == [0, 128, 255]


@pytest.mark.parametrize("mean", [3.0, 60.0, 99.0, 101.0, 400.0, 5000.0])
def test_shot_noise_has_poisson_moments_either_side_of_the_normal_switch(mean):
    from sim.imaging import shot_noise

    counts = shot_noise(np.full(400_000, mean, np.float32), np.random.default_rng(3))
    assert counts.dtype == np.float32 and np.array_equal(counts, np.round(counts))
    assert counts.mean() == pytest.approx(mean, rel=0.01, abs=0.02)
    assert counts.var() == pytest.approx(mean, rel=0.02)
    assert counts.min() >= 0


def test_shot_noise_repeats_itself_for_a_seed():
    from sim.imaging import shot_noise

    lam = np.random.default_rng(0).random((64, 64, 3), np.float32) * 300
    a = shot_noise(lam, np.random.default_rng(9))
    assert np.array_equal(a, shot_noise(lam, np.random.default_rng(9)))
    assert not np.array_equal(a, shot_noise(lam, np.random.default_rng(10)))


def test_the_coding_table_gives_the_nearest_srgb_code():
    x = np.concatenate([np.linspace(0, 1, 200_001), [-0.5, 2.0]]).astype(np.float32)
    exact = np.clip(srgb_encode(x.astype(np.float64)), 0, 1) * 255  # in double precision
    code = to_uint8(x)
    assert code.dtype == np.uint8
    clear = np.abs(exact - np.floor(exact) - 0.5) > 1e-4  # not on a rounding tie
    assert np.array_equal(code[clear], np.round(exact[clear]).astype(np.uint8))
    assert code[-2:].tolist() == [0, 255]


def test_large_frames_are_metered_on_a_regular_subset_within_a_fraction_of_all_pixels():
    from sim.imaging import metering_stride

    assert metering_stride(480, 640) == 1 and metering_stride(1920, 3840) == 4
    rng = np.random.default_rng(5)
    # A wall-like frame: smooth shading, fine texture, a clipped highlight.
    y, x = np.mgrid[0:1920, 0:3840].astype(np.float32)
    shade = 0.02 + 0.3 * np.exp(-(((x - 1900) / 900) ** 2) - ((y - 960) / 500) ** 2)
    grain = rng.lognormal(0, 0.4, (1920, 3840)).astype(np.float32)
    luma = shade * grain
    luma[900:1000, 1800:2000] = 5.0
    signal = np.repeat(luma[..., None], 3, axis=2)
    weights = np.ones((1920, 3840), np.float32)
    every = metered_factor(signal, weights, 0.18, stride=1)
    assert metered_factor(signal, weights, 0.18) == pytest.approx(every, rel=2e-3)


def test_the_sensor_image_is_the_same_at_any_thread_count(monkeypatch):
    from types import SimpleNamespace

    from sim.render import sensor_image
    from sim.seeding import stream

    cam = SimpleNamespace(noise=True, full_well=8000.0, read_noise=3.0)
    signal = np.random.default_rng(1).random((61, 90, 3), np.float32) * 0.3
    valid = np.ones((61, 90), bool)
    valid[:, :5] = False
    images = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("BOREBENCH_THREADS", threads)
        images.append(sensor_image(signal, 1.5, cam, valid, stream(7, "noise", 3)))
    assert all(np.array_equal(images[0], im) for im in images[1:])
    assert images[0][:, :5].max() == 0 and images[0][:, 5:].mean() > 10
    other = sensor_image(signal, 1.5, cam, valid, stream(7, "noise", 4))
    assert not np.array_equal(images[0], other)
    # Every band is noisy: no band repeats another's draws or is left clean.
    clean = to_uint8(np.clip(signal * 1.5, 0, 1))
    assert all((images[0][r] != clean[r]).mean() > 0.3 for r in range(0, 61, 8))
