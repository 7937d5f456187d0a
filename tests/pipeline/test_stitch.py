"""Stitching: weighted averages, placement by s, exposure gains."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.stitch import (
    Blender,
    align_strips,
    chain_gains,
    confs,
    fit_drift,
    gain_sample,
    integrate_drift,
    luminance,
    normalised_strip,
    pair_gain,
    pair_offset,
)


def test_weighted_average_of_overlapping_strips():
    blender = Blender(10, 4)
    a = np.dstack([np.full((6, 4, 3), 200, np.uint8), np.full((6, 4), 255, np.uint8)])
    b = np.dstack([np.full((6, 4, 3), 100, np.uint8), np.full((6, 4), 51, np.uint8)])
    blender.add(0, a)
    blender.add(4, b)  # rows 4..9, a fifth of the weight
    pano, covered = blender.result(min_weight=0.01)
    assert covered.all()
    expected = (200 * 1.0 + 100 * 0.2) / 1.2
    assert pano[4, 0, 0] == pytest.approx(expected, abs=1)
    assert pano[0, 0, 0] == 200 and pano[9, 0, 0] == 100  # only one strip there


def test_zero_weight_leaves_a_hole():
    blender = Blender(4, 4)
    strip = np.dstack([np.full((4, 4, 3), 50, np.uint8), np.zeros((4, 4), np.uint8)])
    strip[:2, :, 3] = 255
    blender.add(0, strip)
    pano, covered = blender.result(min_weight=0.01)
    assert covered[:2].all() and not covered[2:].any() and (pano[2:] == 0).all()


def test_pair_gain_measures_exposure_in_the_overlap():
    rng = np.random.default_rng(0)
    tex = rng.uniform(0.05, 0.6, (20, 30)).astype(np.float32)

    def strip(gain):
        rgb = np.clip((tex * gain) ** (1 / 2.2) * 255, 0, 255).astype(np.uint8)
        return np.dstack([np.repeat(rgb[..., None], 3, 2), np.full((20, 30), 255, np.uint8)])

    a, b = strip(1.0), strip(0.5)  # b exposed half as much
    la, lb = (luminance(a), a[..., 3]), (luminance(b), b[..., 3])
    assert pair_gain((0, *la), (0, *lb)) == pytest.approx(2.0, rel=0.02)
    assert pair_gain((0, *la), (40, *lb)) == 1.0  # no overlap, no information


def test_gain_from_the_grid_samples_matches_the_full_overlap():
    # Two strips of a lit wall, overlapping at rows that do not fall on the sample grid,
    # the second exposed 0.7 as much and lit unevenly: the sampled gain is the full one.
    rng = np.random.default_rng(4)
    wall = rng.uniform(0.05, 0.7, (400, 120)).astype(np.float32)
    light = np.linspace(0.6, 1.0, 400, dtype=np.float32)[:, None]

    def strip(row0, rows, gain):
        lin = wall[row0 : row0 + rows] * light[row0 : row0 + rows] * gain
        rgb = np.clip(lin ** (1 / 2.2) * 255, 0, 255).astype(np.uint8)
        alpha = np.tile(np.linspace(30, 255, rows).astype(np.uint8)[:, None], (1, 120))
        return np.dstack([np.repeat(rgb[..., None], 3, 2), alpha])

    a, b = (13, strip(13, 250, 1.0)), (101, strip(101, 250, 0.7))
    full = pair_gain(*[(r0, luminance(s), s[..., 3]) for r0, s in (a, b)])
    sampled = pair_gain(gain_sample(*a), gain_sample(*b))
    assert full == pytest.approx(1 / 0.7, rel=0.02)
    assert sampled == pytest.approx(full, rel=0.005)
    assert gain_sample(*a)[0] * 4 >= 13 and gain_sample(*b)[0] * 4 >= 101  # on the grid


def test_chain_gains_keeps_flicker_but_removes_lighting_drift():
    # A steady 10 % drop per step (lighting bias) with one frame flashing 1.5x.
    pairs = [0.9] * 10
    pairs[4], pairs[5] = 0.9 / 1.5, 0.9 * 1.5
    gains = chain_gains(pairs)
    assert gains[5] / np.median(gains) == pytest.approx(1 / 1.5, rel=0.05)
    assert np.exp(np.mean(np.log(gains))) == pytest.approx(1.0)
    assert np.std(np.log(np.delete(gains, 5))) < 0.05


def _texture_strip(tex: np.ndarray, row0: int, rows: int, shift: float) -> np.ndarray:
    """RGBA strip of `rows` rows of a texture starting at row0 + shift (sub-pixel)."""
    import cv2

    m = np.float32([[1, 0, 0], [0, 1, row0 + shift]])
    grey = cv2.warpAffine(
        tex, m, (tex.shape[1], rows), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP
    )
    rgb = np.clip(grey * 255, 0, 255).astype(np.uint8)
    return np.dstack([np.repeat(rgb[..., None], 3, 2), np.full(grey.shape, 255, np.uint8)])


@pytest.fixture(scope="module")
def wall_texture() -> np.ndarray:
    import cv2

    rng = np.random.default_rng(3)
    noise = rng.uniform(0, 1, (700, 160)).astype(np.float32)
    return cv2.GaussianBlur(noise, (0, 0), 2.0) * 3 - 1


def test_pair_offset_measures_a_known_shift(wall_texture):
    def norm(rgba):
        return normalised_strip(luminance(rgba), rgba[..., 3], 8.0)

    a = (0, norm(_texture_strip(wall_texture, 0, 300, 0.0)))
    # b claims to start at row 50 but really holds the wall from row 51.5
    b = (50, norm(_texture_strip(wall_texture, 50, 300, 1.5)))
    dr, dc, score = pair_offset(a, b, search=4)
    assert dr == pytest.approx(1.5, abs=0.25) and dc == pytest.approx(0.0, abs=0.25)
    assert score > 0.8


def test_fit_drift_recovers_scale_and_bias_despite_outliers():
    rng = np.random.default_rng(1)
    sep = rng.uniform(20, 200, 400)
    d = 0.003 * sep - 0.1 + rng.normal(0, 0.03, 400)
    d[:20] = rng.uniform(-5, 5, 20)  # mismatches
    b, c, keep = fit_drift(sep, d, np.ones_like(sep))
    assert b == pytest.approx(0.003, rel=0.05) and c == pytest.approx(-0.1, abs=0.02)
    assert not keep[:20].all()


def test_scale_alignment_undoes_a_stretched_placement(wall_texture):
    # Strips placed 0.5 % too far apart along s: each one's true start is row0 / 1.005.
    loaded = [(r0, _texture_strip(wall_texture, 0, 250, r0 / 1.005)) for r0 in range(0, 420, 20)]
    conf = confs["weighted"].model_copy(
        update={"align_search_mm": 0.6, "align_window_mm": 0.0, "align_min_pairs": 10}
    )
    offsets, info = align_strips(loaded, px_per_m=10_000.0, conf=conf)
    assert info["s_scale_correction"] == pytest.approx(-0.005, rel=0.2)
    rows = np.array([r0 for r0, _ in loaded], float)
    placed = rows + offsets[:, 0]
    assert np.ptp(placed - rows / 1.005) < 0.5  # a common shift is free


def test_integrate_drift_of_a_constant_slope_is_a_line():
    rows = np.arange(0.0, 1000.0, 10.0)
    shift = integrate_drift(rows, np.full(len(rows), 0.002))
    assert np.allclose(np.diff(shift), 0.02) and abs(np.median(shift)) < 1e-9
