"""Laser-profile metrics on analytic rings, stripes and walls."""

import math

import numpy as np
import pytest

from bench.metrics.profile import (
    axis_angle,
    extraction_errors,
    gom_statistics,
    ring_size,
    signed_deviation,
    visible_runs,
)


def tilted_ring(major: float, minor: float, n: int = 720, tilt_deg: float = 7.0) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    flat = np.column_stack([major / 2 * np.cos(t), minor / 2 * np.sin(t), np.zeros(n)])
    a = math.radians(tilt_deg)
    rot = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    return flat @ rot.T + [0.01, -0.02, 0.3]


def test_ring_size_of_a_circle_and_of_an_ellipse_in_a_tilted_plane():
    circle = ring_size(tilted_ring(0.08, 0.08))
    assert circle["diameter"] == pytest.approx(0.08, abs=1e-9)
    assert circle["ovality"] == pytest.approx(0, abs=1e-9)
    oval = ring_size(tilted_ring(0.1515, 0.1485))
    assert oval["ovality"] == pytest.approx(0.003 / 0.15, rel=1e-6)
    assert oval["diameter"] == pytest.approx(0.15, rel=1e-4)


def test_ring_size_with_a_missing_arc_and_noise_stays_close():
    ring = tilted_ring(0.1515, 0.1485, n=2000)
    keep = np.ones(len(ring), bool)
    keep[100:300] = False  # a hole: no stripe there
    noisy = ring[keep] + np.random.default_rng(0).normal(0, 2e-5, (keep.sum(), 3))
    size = ring_size(noisy)
    assert size["ovality"] == pytest.approx(0.02, abs=1e-3)
    assert size["diameter"] == pytest.approx(0.15, abs=1e-4)


def test_signed_deviation_is_positive_outside_the_wall():
    axis = np.zeros((2, 3))
    closest = np.array([[0.04, 0, 0], [0, 0.04, 0]])
    points = np.array([[0.0401, 0, 0], [0, 0.0398, 0]])
    np.testing.assert_allclose(signed_deviation(points, closest, axis), [1e-4, -2e-4], atol=1e-12)


def test_gom_statistics():
    stats = gom_statistics(np.array([-2.0, 1.0, 1.0, 4.0]))
    assert stats == {
        "mean_abs": 2.0,
        "mean": 1.0,
        "max": 4.0,
        "min": -2.0,
        "sigma": pytest.approx(math.sqrt(4.5)),
        "points": 4,
    }
    assert gom_statistics(np.array([])) == {}


def test_extraction_error_against_a_projected_circle_with_a_hidden_arc():
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    truth = np.column_stack([320 + 150 * np.cos(t), 240 + 150 * np.sin(t)])
    visible = ~((t > 1) & (t < 1.5))
    found = np.column_stack([320 + 150.3 * np.cos(t[::10]), 240 + 150.3 * np.sin(t[::10])])
    err = extraction_errors(found, truth, visible)
    assert np.nanmedian(err) == pytest.approx(0.3, abs=0.01)
    # Points where the truth stripe is hidden are far from every visible run.
    inside_gap = (t[::10] > 1.1) & (t[::10] < 1.4)
    assert err[inside_gap].min() > 10
    assert len(visible_runs(truth, visible, 8)) == 2


def test_axis_angle():
    assert axis_angle(np.array([0, 0, 1.0]), np.array([0, math.sin(0.01), math.cos(0.01)])) == (
        pytest.approx(0.01)
    )
