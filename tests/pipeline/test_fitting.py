"""Section fits on analytic noisy point clouds with outliers, and sections along bends."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.fitting import (
    Path3,
    box_residuals,
    fit_box,
    fit_cylinder,
    fit_sections,
    perpendicular_basis,
)


def cylinder_cloud(
    rng, centre, axis, radius, length=0.1, n=3000, arc=2 * math.pi, noise=5e-5, outliers=0.1
):
    e1, e2 = perpendicular_basis(axis)
    t = rng.uniform(0, length, n)
    phi = rng.uniform(0, arc, n)
    pts = (
        centre
        + np.outer(t, axis)
        + radius * (np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2))
    )
    pts += rng.normal(0, noise, pts.shape)
    bad = rng.random(n) < outliers
    pts[bad] += rng.normal(0, radius / 2, (bad.sum(), 3))
    return pts


@pytest.mark.parametrize("arc", [2 * math.pi, 1.3 * math.pi])  # all round, or one side missing
def test_cylinder_fit_recovers_radius_axis_and_position(arc):
    rng = np.random.default_rng(0)
    axis = np.array([1.0, 0.2, -0.1])
    axis /= np.linalg.norm(axis)
    centre = np.array([0.01, -0.02, 0.03])
    pts = cylinder_cloud(rng, centre, axis, 0.0075, arc=arc)
    start_c = centre + np.array([0.001, 0.001, -0.001])
    start_a = axis + np.array([0.0, 0.05, 0.05])
    c, a, r, _ = fit_cylinder(pts, start_c, start_a, radius=None, radius0=0.006)
    assert r == pytest.approx(0.0075, rel=2e-3)
    assert math.degrees(math.acos(min(1, abs(a @ axis)))) < 0.1
    assert np.linalg.norm(np.cross(c - centre, axis)) < 2e-5
    # With the radius fixed, the same axis comes back.
    c2, a2, r2, _ = fit_cylinder(pts, start_c, start_a, radius=0.0075)
    assert r2 == 0.0075 and abs(a2 @ axis) > math.cos(math.radians(0.1))


def box_cloud(rng, centre, axis, up, w, h, length=0.05, n=4000):
    """Points on the four walls of a w × h box section along `axis` (up: the h side's
    direction), with noise and 10 % outliers; and which are the outliers."""
    right = np.cross(axis, up)
    side, u = rng.integers(0, 4, n), rng.uniform(-0.5, 0.5, n)
    x = np.select([side == 0, side == 1, side == 2], [u * w, np.full(n, w / 2), u * w], -w / 2)
    y = np.select(
        [side == 0, side == 1, side == 2], [np.full(n, h / 2), u * h, np.full(n, -h / 2)], u * h
    )
    pts = centre + np.outer(rng.uniform(0, length, n), axis) + np.outer(x, right) + np.outer(y, up)
    pts += rng.normal(0, 3e-5, pts.shape)
    bad = rng.random(n) < 0.1
    pts[bad] += rng.normal(0, 0.004, (bad.sum(), 3))
    return pts, bad


def test_box_fit_recovers_pose_with_known_size():
    rng = np.random.default_rng(1)
    axis, up = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.1, 1.0])
    up -= up.dot(axis) * axis
    up /= np.linalg.norm(up)
    right = np.cross(axis, up)
    w, h = 0.02, 0.014
    centre = np.array([0.1, 0.0, 0.2])
    pts, bad = box_cloud(rng, centre, axis, up, w, h)
    rot = math.radians(4)
    up0 = math.cos(rot) * up + math.sin(rot) * right
    c, a, u_fit, k, res = fit_box(pts, centre + [0.001, 0, -0.001], axis + [0.03, 0, 0], up0, w, h)
    assert k == 1.0
    assert math.degrees(math.acos(min(1, abs(a @ axis)))) < 0.1
    assert math.degrees(math.acos(min(1, abs(u_fit @ up)))) < 0.2
    assert np.linalg.norm(np.cross(c - centre, axis)) < 5e-5
    assert np.median(np.abs(box_residuals(pts[~bad], c, a, u_fit, w, h))) < 5e-5
    # A free scale recovers the size from a guess 20 % off.
    *_, k, _ = fit_box(pts, c, a, u_fit, 1.2 * w, 1.2 * h, free_scale=True)
    assert k * 1.2 == pytest.approx(1.0, rel=2e-3)


@pytest.mark.parametrize("turn_deg", [0, 60, 90])
def test_free_size_box_sections_find_the_oblong_box_from_any_roll(turn_deg):
    """A 30 × 20 mm duct whose sections start with their up a quarter turn off: each
    keeps the known shape and still finds its size (a fit left at the swapped sides
    comes out 1.5 times too large)."""
    rng = np.random.default_rng(3)
    axis, up = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    w, h = 0.03, 0.02
    pts, _ = box_cloud(rng, np.zeros(3), axis, up, w, h, length=0.12, n=12000)
    path = Path3.through(np.array([[0.0, 0.001, -0.001], [0.12, 0.001, -0.001]]))
    turn = math.radians(turn_deg)
    hint = math.cos(turn) * up + math.sin(turn) * np.cross(axis, up)
    sections = fit_sections(
        pts, path, "box", w, width=0.8 * w, height=0.8 * h, up_hint=hint, free_radius=True
    )
    assert len(sections) >= 3
    for sec in sections:
        assert sec.width == pytest.approx(w, rel=0.01) and sec.height == pytest.approx(h, rel=0.01)
        assert abs(sec.up @ up) > math.cos(math.radians(1))


def test_sections_follow_a_bend():
    """A 90° bend of 60 mm radius: sliced fits with the radius fixed track the axis."""
    rng = np.random.default_rng(2)
    bend_r, r = 0.06, 0.0075
    phi = rng.uniform(0, math.pi / 2, 20000)
    psi = rng.uniform(0, 2 * math.pi, 20000)
    # Torus piece in the XY plane, centreline from (0, 0) turning toward +Y.
    centre_line = np.stack([bend_r * np.sin(phi), bend_r * (1 - np.cos(phi)), 0 * phi], 1)
    normal = np.stack([-np.sin(phi), np.cos(phi), 0 * phi], 1)
    pts = centre_line + r * (np.cos(psi)[:, None] * normal + np.sin(psi)[:, None] * [0, 0, 1])
    pts += rng.normal(0, 3e-5, pts.shape)
    g = np.linspace(0, math.pi / 2, 60)
    path = Path3.through(
        np.stack([bend_r * np.sin(g), bend_r * (1 - np.cos(g)), 0 * g], 1) + np.array([0, 0, 0.002])
    )  # a camera path off the axis
    sections = fit_sections(pts, path, "round", 2 * r, radius=r)
    assert len(sections) >= 5
    for sec in sections:
        # Each section's axis is tangent to the bend where its centre is.
        ang = math.atan2(sec.centre[0], bend_r - sec.centre[1])
        true_t = np.array([math.cos(ang), math.sin(ang), 0.0])
        assert math.degrees(math.acos(min(1, abs(sec.axis @ true_t)))) < 3.0
        dist = abs(math.hypot(sec.centre[0], sec.centre[1] - bend_r) - bend_r)
        # A straight section on a 60 mm bend: off the arc by about a third of its sagitta.
        assert dist < 4e-4 and abs(sec.centre[2]) < 2e-4
