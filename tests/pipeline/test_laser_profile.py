"""The laser profiler's math (pipeline/laser_geometry.py, ring_fit.py) on synthetic rings."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pycolmap
import pytest

from formats.errors import InputError
from formats.laser import Laser, parse_laser
from pipeline.laser_geometry import (
    RingConf,
    calibrate_laser,
    expected_band,
    extract_ring,
    intersect_cone,
    pixel_rays,
    project_points,
    radial_scan,
    stripe_points_in_pipe,
    triangulate,
    trim_gap_edges,
)
from pipeline.ring_fit import defects_along_ring, fit_circle, fit_ellipse

H, W = 480, 640


def fisheye(k=(0.0, 0.0, 0.0, 0.0)) -> pycolmap.Camera:
    f = 240 / math.radians(95)  # 190° across the image height
    return pycolmap.Camera(
        model="OPENCV_FISHEYE", width=W, height=H, params=[f, f, 320.0, 240.0, *k], camera_id=1
    )


def led_background(rng: np.random.Generator) -> np.ndarray:
    """A white-LED-lit textured wall: bright centre, falling off, grey texture, noise."""
    v, u = np.mgrid[0:H, 0:W] + 0.5
    base = 40 + 90 * np.exp(-((u - 320) ** 2 + (v - 240) ** 2) / (2 * 180.0**2))
    texture = cv2.GaussianBlur(rng.normal(0, 30, (H, W)), (0, 0), 1.5)
    return (base + texture)[..., None] * np.array([1.0, 0.97, 0.92])


def stripe_image(
    rng, radius_at, sigma=1.0, amp=110.0, gain=1.0, ghost=None, background=True
) -> np.ndarray:
    """A red stripe whose centre lies at image radius radius_at(φ) about (320, 240), a
    Gaussian of `sigma` px across it; `gain` > 1 saturates it; ghost (dr, amp): a wider
    ring `dr` px farther out."""
    v, u = np.mgrid[0:H, 0:W] + 0.5
    du, dv = u - 320.0, v - 240.0
    r, phi = np.hypot(du, dv), np.mod(np.arctan2(dv, du), 2 * np.pi)
    rc = radius_at(phi)
    img = led_background(rng) if background else np.zeros((H, W, 3))
    stripe = amp * np.exp(-((r - rc) ** 2) / (2 * sigma**2))
    if ghost is not None:
        stripe = stripe + ghost[1] * np.exp(-((r - rc - ghost[0]) ** 2) / (2 * (2 * sigma) ** 2))
    img[..., 0] += gain * stripe
    img[..., 1] += 0.08 * gain * stripe
    img += rng.normal(0, 2.5, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def circle_radius(centre, r0):
    """radius_at(φ) of a circle of radius r0 about `centre`, seen from (320, 240)."""
    o = np.array([320.0, 240.0]) - np.asarray(centre)

    def at(phi):
        b = np.cos(phi) * o[0] + np.sin(phi) * o[1]
        return -b + np.sqrt(b * b - (o @ o - r0**2))

    return at


SCAN = radial_scan(
    W, H, np.array([320.0, 240.0]), 1440, 0.5, band=np.tile([120.0, 190.0], (1440, 1))
)


@pytest.mark.parametrize(
    "case, kw",
    [
        ("gaussian on LED background", {}),
        ("thin stripe", {"sigma": 0.7}),
        ("saturated (flat top)", {"gain": 3.0, "amp": 120.0}),
        ("ghost brighter than the stripe", {"ghost": (14.0, 160.0)}),
        ("dark frame, LEDs off", {"background": False, "amp": 60.0}),
    ],
)
def test_ring_extraction_is_subpixel(case, kw):
    rng = np.random.default_rng(7)
    truth = circle_radius((323.6, 237.3), 151.37)
    image = stripe_image(rng, truth, **kw)
    if "gain" in kw:
        assert (image[..., 0] == 255).sum() > 1000, "the stripe should be saturated"
    r = extract_ring(image, SCAN)
    err = r - truth(SCAN.phi)
    assert np.isfinite(r).mean() > 0.99, case
    assert np.nanmedian(np.abs(err)) < 0.05, case
    assert np.nanpercentile(np.abs(err), 95) < 0.15, case
    assert np.nanmax(np.abs(err)) < 0.2, case


def test_ring_extraction_no_stripe_and_gaps():
    rng = np.random.default_rng(3)
    blank = np.clip(led_background(rng), 0, 255).astype(np.uint8)
    assert np.isnan(extract_ring(blank, SCAN)).all()
    white = np.full((H, W, 3), 255, np.uint8)  # a saturated frame: no red contrast
    assert np.isnan(extract_ring(white, SCAN)).all()
    truth = circle_radius((320.0, 240.0), 150.0)
    image = stripe_image(rng, truth)
    v, u = np.mgrid[0:H, 0:W]
    image[(u > 320) & (v < 240)] = 60  # a quarter of the ring lost (a slot)
    r = extract_ring(image, SCAN)
    quarter = (SCAN.phi > 1.5 * np.pi + 0.05) & (SCAN.phi < 2 * np.pi - 0.05)
    assert np.isnan(r[quarter]).all()
    assert np.isfinite(r[~quarter & ((SCAN.phi < 1.45 * np.pi) & (SCAN.phi > 0.05))]).mean() > 0.99


def test_a_hole_with_dim_light_on_its_far_bore_loses_only_the_hole():
    """Inside a hole the innermost candidate is the hole's far bore face, lit by stray
    laser light: nearer the image centre than the stripe and a third as bright. It must
    not steer the continuity reference: the stripe is kept up to the rims and the gap is
    the hole's (before: 0.6 mm lost before each rim of stainless-80mm's 3 mm hole)."""
    rng = np.random.default_rng(5)
    truth = circle_radius((320.0, 240.0), 150.0)
    image = stripe_image(rng, truth).astype(float)
    v, u = np.mgrid[0:H, 0:W] + 0.5
    phi = np.mod(np.arctan2(v - 240, u - 320), 2 * np.pi)
    r = np.hypot(u - 320, v - 240)
    hole = np.abs(phi - 1.0) < 0.04  # 0.08 rad: 23 of the 1440 lines
    near = np.abs(r - 150) < 4
    image[hole & near] = led_background(rng)[hole & near]  # no stripe on the hole
    stray = hole & (np.abs(phi - 1.0) < 0.035)
    glow = 40.0 * np.exp(-((r - 144.0) ** 2) / 2.0)  # 6 px nearer the centre
    image[..., 0] += np.where(stray, glow, 0.0)
    image = np.clip(np.round(image), 0, 255).astype(np.uint8)
    found = extract_ring(image, SCAN)
    inside = np.abs(SCAN.phi - 1.0) < 0.04 - 0.01  # a pixel (0.007 rad) off the rims
    outside = (np.abs(SCAN.phi - 1.0) > 0.04 + 0.01) & (np.abs(SCAN.phi - 1.0) < 0.3)
    assert np.isnan(found[inside]).all()
    assert np.isfinite(found[outside]).all()
    assert np.abs(found[outside] - truth(SCAN.phi[outside])).max() < 0.2


def test_rays_match_pycolmap_and_project_back():
    cam = fisheye((0.02, -0.01, 0.003, -0.001))
    rng = np.random.default_rng(0)
    pix = rng.uniform([160, 80], [480, 400], (500, 2))
    ours = pixel_rays(cam, pix)
    ref = np.asarray(cam.cam_ray_from_img(pix))
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    front = ref[:, 2] > 0.05
    assert front.sum() > 400
    assert np.abs(ours[front] - ref[front]).max() < 1e-9
    np.testing.assert_allclose(project_points(cam, ours), pix, atol=1e-6)
    # Past 90° (190° lens): still a round trip.
    wide = np.array([[320 + 235.0, 240.0], [320.0, 240 - 238.0]])
    rays = pixel_rays(cam, wide)
    assert (rays[:, 2] < 0).all()
    np.testing.assert_allclose(project_points(cam, rays), wide, atol=1e-6)


def test_cone_intersection_closed_form():
    rng = np.random.default_rng(1)
    apex, axis = np.array([0.001, -0.0005, 0.02]), np.array([0.05, -0.02, 1.0])
    axis /= np.linalg.norm(axis)
    for alpha in (180.0, 150.0, 210.0):
        rays = rng.normal(size=(300, 3)) + [0, 0, 0.5]
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        t = intersect_cone(rays, apex, axis, math.radians(alpha) / 2)
        x = rays * t[:, None]
        hit = np.isfinite(t)
        assert hit.mean() > 0.2
        w = x[hit] - apex
        ang = np.arccos(np.clip(w @ axis / np.linalg.norm(w, axis=1), -1, 1))
        np.testing.assert_allclose(ang, math.radians(alpha) / 2, atol=1e-9)


def pipe_laser() -> Laser:
    return Laser(baseline_m=0.02, pitch_deg=0.8, yaw_deg=-0.6, offset_m=(0.0004, -0.0003))


def plane_cylinder(laser: Laser, radius: float, centre=(0.0, 0.0), n=4000) -> np.ndarray:
    """Points of the intersection of the laser plane with the cylinder about +z."""
    psi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    xy = np.asarray(centre) + radius * np.stack([np.cos(psi), np.sin(psi)], 1)
    a, nrm = laser.apex, laser.axis
    z = (nrm @ a - xy @ nrm[:2]) / nrm[2]
    return np.column_stack([xy, z])


def test_triangulation_against_plane_cylinder_intersection():
    """Project the analytic plane–cylinder curve through the camera, draw it, extract it,
    triangulate: the points lie on the cylinder and on the plane."""
    cam, laser, radius, off = (
        fisheye((0.01, -0.004, 0.0, 0.0)),
        pipe_laser(),
        0.04,
        (0.001, -0.0015),
    )
    curve = plane_cylinder(laser, radius, off)
    pix = project_points(cam, curve)
    d = pix - [320.0, 240.0]
    ang, rad = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi), np.hypot(d[:, 0], d[:, 1])
    order = np.argsort(ang)
    ang, rad = ang[order], rad[order]

    def radius_at(phi):
        return np.interp(phi, ang, rad, period=2 * np.pi)

    image = stripe_image(np.random.default_rng(5), radius_at)
    band = expected_band(
        cam,
        replace(laser, pitch_deg=0, yaw_deg=0, offset_m=(0, 0)),
        np.array([320.0, 240.0]),
        np.arange(1440) * (2 * np.pi / 1440),
        (0.75 * radius, 1.25 * radius),
    )
    scan = radial_scan(W, H, np.array([320.0, 240.0]), 1440, 0.5, band=band)
    r = extract_ring(image, scan, RingConf())
    ok = np.isfinite(r)
    assert ok.mean() > 0.99
    px_err = np.abs(r - radius_at(scan.phi))[ok]
    assert np.median(px_err) < 0.05 and np.percentile(px_err, 95) < 0.12
    pts = triangulate(cam, laser, scan.pixels(r)[ok])
    dist = np.hypot(pts[:, 0] - off[0], pts[:, 1] - off[1]) - radius
    # About 0.7 mm per pixel across the stripe here (a 20 mm baseline in an 80 mm pipe).
    assert np.abs(np.median(dist)) < 1e-5  # metres
    assert np.median(np.abs(dist)) < 2e-5 and np.percentile(np.abs(dist), 95) < 8e-5
    np.testing.assert_allclose((pts - laser.apex) @ laser.axis, 0, atol=1e-12)
    circle = fit_circle(np.column_stack([pts[:, 0], pts[:, 1]]))
    assert abs(circle.diameter - 2 * radius) < 1e-5
    np.testing.assert_allclose(circle.centre, off, atol=1e-5)


def test_calibration_recovers_plane_misalignment():
    """Stripe pixels of the true laser inside a reference pipe, seen from known poses:
    the fitted plane recovers baseline, pitch and yaw from a nominal start."""
    cam, truth, radius = fisheye(), pipe_laser(), 0.04
    nominal = Laser(baseline_m=0.018)
    rng = np.random.default_rng(2)
    pts_all = []
    for k in range(5):
        tilt = math.radians(1.5 * (k - 2))
        c, s = math.cos(tilt), math.sin(tilt)
        pipe_from_cam = np.eye(4)
        pipe_from_cam[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
        pipe_from_cam[:3, 3] = [0.002 * (k - 2), -0.001 * k, 0.1 + 0.005 * k]
        cam_from_pipe = np.linalg.inv(pipe_from_cam)
        # The true lit curve: the laser plane (camera frame) on the pipe wall.
        psi = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
        rays = np.column_stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)])
        # Points on the wall in the laser plane: march along each in-plane direction.
        e = rays - truth.axis * (rays @ truth.axis)[:, None]
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        o = (pipe_from_cam[:3, :3] @ truth.apex) + pipe_from_cam[:3, 3]
        dp = e @ pipe_from_cam[:3, :3].T
        from pipeline.laser_geometry import intersect_cylinder

        t = intersect_cylinder(np.broadcast_to(o, dp.shape), dp, radius)
        wall_cam = truth.apex + e * t[:, None]
        pix = project_points(cam, wall_cam) + rng.normal(0, 0.05, (len(e), 2))
        pts_all.append(stripe_points_in_pipe(cam, pix, pipe_from_cam, radius))
        assert np.abs(cam_from_pipe[:3, :3] @ cam_from_pipe[:3, :3].T - np.eye(3)).max() < 1e-12
    cal = calibrate_laser(np.concatenate(pts_all), nominal)
    assert abs(cal.laser.baseline_m - truth.baseline_m) < 2e-5  # 0.02 mm
    assert abs(cal.laser.pitch_deg - truth.pitch_deg) < 0.02
    assert abs(cal.laser.yaw_deg - truth.yaw_deg) < 0.02
    assert cal.rms_m < 2e-5


def test_calibration_recovers_a_cone():
    truth = Laser(
        baseline_m=0.015,
        opening_angle_deg=160,
        pitch_deg=1.0,
        yaw_deg=0.5,
        offset_m=(0.0005, -0.0002),
    )
    nominal = Laser(baseline_m=0.016, opening_angle_deg=162)
    rng = np.random.default_rng(4)
    rays = rng.normal(size=(4000, 3)) + [0, 0, 0.8]
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    t = intersect_cone(rays, truth.apex, truth.axis, truth.half_angle)
    pts = (rays * t[:, None])[np.isfinite(t) & (t < 0.2)]
    pts += rng.normal(0, 5e-6, pts.shape)
    cal = calibrate_laser(pts, nominal, fit_opening_angle=True)
    assert abs(cal.laser.opening_angle_deg - 160) < 0.05
    assert abs(cal.laser.baseline_m - truth.baseline_m) < 2e-5
    assert abs(cal.laser.pitch_deg - 1.0) < 0.05 and abs(cal.laser.yaw_deg - 0.5) < 0.05
    np.testing.assert_allclose(cal.laser.offset_m, truth.offset_m, atol=2e-5)


def oval_ring(rng, a=0.0402, b=0.0398, angle=0.4, centre=(0.001, -0.002), noise=2e-5):
    psi = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    xy = np.stack([a * np.cos(psi), b * np.sin(psi)], 1)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    q = xy @ rot.T + centre
    return psi, q + rng.normal(0, noise, q.shape)


def test_ellipse_recovers_ovality_despite_a_dent():
    rng = np.random.default_rng(0)
    psi, q = oval_ring(rng)
    dent = (psi > 1.0) & (psi < 1.2)
    centre = np.array([0.001, -0.002])
    q[dent] -= 0.001 * (q[dent] - centre) / np.linalg.norm(q[dent] - centre, axis=1)[:, None]
    ell = fit_ellipse(q)
    assert abs(ell.ovality - 0.01) < 1e-4  # 0.01 % of the 1 % ovality
    assert abs(ell.a - 0.0402) < 5e-6 and abs(ell.b - 0.0398) < 5e-6
    assert abs(ell.angle - 0.4) < 0.02
    np.testing.assert_allclose(ell.centre, centre, atol=5e-6)
    circle = fit_circle(q)
    assert abs(circle.diameter - 0.08) < 2e-5


def test_defects_found_and_sized():
    rng = np.random.default_rng(1)
    psi, q = oval_ring(rng, noise=1e-5)
    centre = np.array([0.001, -0.002])
    dent = (psi > 1.0) & (psi < 1.2)  # 8 mm of the ring, 1 mm deep
    q[dent] -= 0.001 * (q[dent] - centre) / np.linalg.norm(q[dent] - centre, axis=1)[:, None]
    hole = (psi > 3.0) & (psi < 3.075)  # a 3 mm hole: no stripe
    ell = fit_ellipse(q[~hole])
    pts = np.column_stack([q, np.zeros(len(q))])
    idx = np.flatnonzero(~hole)
    found = defects_along_ring(idx, pts[idx], ell.residuals, 1440, np.ones(1440, bool), 2e-4)
    kinds = sorted(d["kind"] for d in found)
    assert kinds == ["inward", "missing"], found
    by = {d["kind"]: d for d in found}
    assert abs(by["missing"]["extent_m"] - 0.003) < 3e-4
    assert abs(by["inward"]["extent_m"] - 0.008) < 4e-4
    assert abs(by["inward"]["max_departure_m"] + 0.001) < 1e-4
    # An unscanned stretch (outside the image) is not a defect.
    scanned = np.ones(1440, bool)
    scanned[hole] = False
    assert [
        d["kind"] for d in defects_along_ring(idx, pts[idx], ell.residuals, 1440, scanned, 2e-4)
    ] == ["inward"]


def test_a_holes_size_leaves_out_its_lit_rim():
    """A 3 mm hole with two samples of stray light departing inward on either side of
    it: the run is wider, the hole's own extent is that of the missing stripe."""
    rng = np.random.default_rng(2)
    psi, q = oval_ring(rng, noise=1e-5)
    hole = (psi > 3.0) & (psi < 3.075)
    rim = np.flatnonzero(hole)[[0, 1, -2, -1]]
    hole[rim] = False
    centre = np.array([0.001, -0.002])
    q[rim] -= 0.002 * (q[rim] - centre) / np.linalg.norm(q[rim] - centre, axis=1)[:, None]
    idx = np.flatnonzero(~hole)
    ell = fit_ellipse(q[idx])
    pts = np.column_stack([q, np.zeros(len(q))])
    (found,) = defects_along_ring(idx, pts[idx], ell.residuals, 1440, np.ones(1440, bool), 2e-4)
    assert found["kind"] == "missing"
    assert abs(found["run_extent_m"] - 0.003) < 3e-4
    assert abs(found["extent_m"] - 0.003 * (len(psi[hole]) / (len(psi[hole]) + 4))) < 3e-4
    assert found["extent_m"] < found["run_extent_m"] - 2e-4


def test_stray_light_far_off_the_ring_is_dropped_before_the_fits():
    from pipeline.laser_profiles import ring_fits

    rng = np.random.default_rng(3)
    psi, q = oval_ring(rng, noise=1e-5)
    ghost = (psi > 2.0) & (psi < 2.3)  # 12 mm of the ring lit 8 mm too far out
    centre = np.array([0.001, -0.002])
    q[ghost] += 0.008 * (q[ghost] - centre) / np.linalg.norm(q[ghost] - centre, axis=1)[:, None]
    circle, ell, keep = ring_fits(q, 0.1)
    np.testing.assert_array_equal(keep, ~ghost)
    assert abs(circle.diameter - 0.08) < 2e-5 and abs(ell.ovality - 0.01) < 1e-4
    circle_all, _, keep_all = ring_fits(q, 0.0)
    assert keep_all.all() and abs(circle_all.diameter - 0.08) > abs(circle.diameter - 0.08)


def test_bad_laser_json_is_one_line():
    with pytest.raises(InputError, match="'baseline_m' missing"):
        parse_laser({}, "observed/laser.json")
    with pytest.raises(InputError, match="'pitch_deg' must be a finite number"):
        parse_laser({"baseline_m": 0.01, "pitch_deg": "1"}, "observed/laser.json")


def test_arc_extents_about_the_ring_centre():
    """A 30 mm gap around an 80 mm ring: 30 mm as an arc about the fitted centre, the
    29.3 mm chord without one."""
    psi = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    centre = np.array([0.001, -0.002, 0.0])
    pts = centre + 0.04 * np.column_stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)])
    gap = np.abs(psi - 2.0) < 0.015 / 0.04
    idx = np.flatnonzero(~gap)
    res = np.zeros(len(idx))
    scanned = np.ones(1440, bool)
    (arc,) = defects_along_ring(idx, pts[idx], res, 1440, scanned, 2e-4, 2, centre, 0.04)
    (chord,) = defects_along_ring(idx, pts[idx], res, 1440, scanned, 2e-4)
    line = 0.04 * 2 * np.pi / 1440
    assert abs(arc["extent_m"] - gap.sum() * line) < 1e-9
    assert abs(arc["extent_m"] - 0.03) < line
    assert abs(chord["extent_m"] - 2 * 0.04 * math.sin(0.015 / 0.04)) < line


def test_gap_edges_widen_over_fading_lines():
    """A gap grows over the neighbouring lines whose stripe is below the ratio of its
    height just beyond that side, only those joined to it; a faint line elsewhere stays."""
    radius = np.full(60, 100.0)
    radius[20:30] = np.nan
    height = np.full(60, 80.0)
    height[[17, 18, 19, 30, 45]] = [50.0, 10.0, 5.0, 12.0, 3.0]
    out = trim_gap_edges(radius, height, 0.2)
    assert np.flatnonzero(np.isnan(out)).tolist() == list(range(18, 31))
    assert np.isfinite(out[45]) and np.isfinite(out[17])
    assert np.array_equal(trim_gap_edges(np.full(5, 1.0), np.zeros(5), 0.2), np.ones(5))
    # Each side against its own stripe: dim (40) on the left, bright (120) on the right.
    # On the left a line of 11 is below 0.3 × 40 = 12 and goes, the 14 beyond it stays;
    # on the right a line of 30 is below 0.3 × 120 = 36 and goes.
    height = np.where(np.arange(60) < 25, 40.0, 120.0)
    height[[18, 19, 30, 31]] = [14.0, 11.0, 30.0, 50.0]
    out = trim_gap_edges(radius, height, 0.3)
    assert np.flatnonzero(np.isnan(out)).tolist() == list(range(19, 31))
    # A gap across the wrap of the circle.
    radius = np.full(60, 100.0)
    radius[[58, 59, 0, 1]] = np.nan
    height = np.full(60, 80.0)
    height[[2, 57]] = 5.0
    out = trim_gap_edges(radius, height, 0.3)
    assert np.flatnonzero(np.isnan(out)).tolist() == [0, 1, 2, 57, 58, 59]


def test_interpolated_chroma_and_smoothed_centres_take_out_the_video_chroma_bias(tmp_path):
    """A stripe through real H.264 (4:2:0: the red contrast at half resolution): decoded
    with the chroma interpolated (formats.video) its centres err far less than with the
    chroma replicated over 2×2 pixels (swscale's unscaled RGB), and centred on the
    smoothed contrast the error's tail is smaller still."""
    import av

    from formats.video import read_frames, write_video

    radius_at = circle_radius((323.3, 237.9), 130.0)
    image = stripe_image(np.random.default_rng(3), radius_at, sigma=0.8)
    write_video(tmp_path / "v.mp4", iter([image, image]), 15.0)
    decoded = [im for _, _, im in read_frames(tmp_path / "v.mp4")][-1]
    with av.open(str(tmp_path / "v.mp4")) as video:
        replicated = [f.to_ndarray(format="rgb24") for f in video.decode(video=0)][-1]
    scan = radial_scan(
        W, H, np.array([320.0, 240.0]), 1440, 0.5, band=np.tile([110.0, 150.0], (1440, 1))
    )

    def errors(frame, blur):
        r = extract_ring(frame, scan, replace(RingConf(), blur_px=blur))
        assert np.isfinite(r).mean() > 0.99
        return np.abs(r - radius_at(scan.phi))[np.isfinite(r)]

    sharp, smooth = errors(decoded, 0.0), errors(decoded, RingConf().blur_px)
    assert np.median(sharp) < 0.7 * np.median(errors(replicated, 0.0))
    assert np.percentile(smooth, 95) < 0.9 * np.percentile(sharp, 95)
    assert np.median(smooth) < 0.04


def test_smoothing_does_not_move_a_lopsided_stripe():
    """A stripe with a long inner flank (a wall seen obliquely): smoothing alone would
    pull its centre inward; the sharp centres' local offset is kept, so the smoothed
    centres are where the sharp ones are on average."""
    radius_at = circle_radius((323.3, 237.9), 130.0)
    rng = np.random.default_rng(4)
    v, u = np.mgrid[0:H, 0:W] + 0.5
    r = np.hypot(u - 320, v - 240)
    rc = radius_at(np.mod(np.arctan2(v - 240, u - 320), 2 * np.pi))
    stripe = 110 * np.exp(-((r - rc) ** 2) / (2 * np.where(r < rc, 1.8, 0.7) ** 2))
    image = led_background(rng)
    image[..., 0] += stripe
    image[..., 1] += 0.08 * stripe
    image = np.clip(np.round(image + rng.normal(0, 2.5, image.shape)), 0, 255).astype(np.uint8)
    scan = radial_scan(
        W, H, np.array([320.0, 240.0]), 1440, 0.5, band=np.tile([110.0, 150.0], (1440, 1))
    )
    signed = {}
    for blur in (0.0, 1.5):
        found = extract_ring(image, scan, replace(RingConf(), blur_px=blur))
        signed[blur] = np.nanmedian(found - radius_at(scan.phi))
    assert abs(signed[1.5] - signed[0.0]) < 0.02
