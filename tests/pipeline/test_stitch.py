"""Stitching: weighted averages, placement by s, exposure gains."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.stitch import Blender, chain_gains, pair_gain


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
    assert pair_gain((0, a), (0, b)) == pytest.approx(2.0, rel=0.02)
    assert pair_gain((0, a), (40, b)) == 1.0  # no overlap, no information


def test_chain_gains_keeps_flicker_but_removes_lighting_drift():
    # A steady 10 % drop per step (lighting bias) with one frame flashing 1.5x.
    pairs = [0.9] * 10
    pairs[4], pairs[5] = 0.9 / 1.5, 0.9 * 1.5
    gains = chain_gains(pairs)
    assert gains[5] / np.median(gains) == pytest.approx(1 / 1.5, rel=0.05)
    assert np.exp(np.mean(np.log(gains))) == pytest.approx(1.0)
    assert np.std(np.log(np.delete(gains, 5))) < 0.05
