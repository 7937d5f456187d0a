"""Geometry scores (bench/geometry.py) on the tiny truth mesh against perturbed copies
whose answers are known: a rigid misalignment that ICP must undo, a missing quarter of
the wall, half of the points pushed off the wall, a surface shrunk inward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.geometry import Surface, geometry_scores
from bench.heatmaps import geometry_image, wall_grid
from bench.metrics.trajectory import Similarity
from bench.score import traversed_range, truth_wall_points
from bench.truth import load_truth


@pytest.fixture(scope="module")
def truth(tiny_dataset):
    return load_truth(tiny_dataset)


@pytest.fixture(scope="module")
def setup(truth):
    tau = truth.tolerance()
    s_range = traversed_range(truth)
    wall = truth_wall_points(truth, *s_range, spacing=tau / 2)
    vertices, triangles = truth.surface()
    return tau, s_range, wall, vertices, triangles


@pytest.fixture(scope="module")
def samples(truth, setup):
    """Points on the truth mesh every τ/2: dense enough to be complete at τ."""
    from bench.metrics.surface import sample_mesh

    tau, _, _, v, t = setup
    return sample_mesh(v, t, tau / 2, seed=2)


def values(result) -> dict[str, float]:
    return {m.name: m.value for m in result.metrics}


def rotation_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def test_tolerance_is_one_percent_of_the_bore(truth):
    assert truth.tolerance() == pytest.approx(0.01 * 0.020)


def test_the_truth_itself_scores_perfectly(truth, setup, samples):
    tau, _, wall, v, t = setup
    v_ = values(geometry_scores(truth, Surface(samples, v, t, "mesh"), wall, None, tau))
    assert v_["geometry_unrefined.accuracy_mean"] < 1e-7
    assert v_["geometry_unrefined.fscore"] == pytest.approx(1.0)
    # Point-to-point ICP between two samplings of one surface moves by a few µm at most.
    assert v_["geometry.accuracy_p95"] < 0.01 * tau and v_["geometry.completeness_mean"] < 1e-6
    assert v_["geometry.fscore"] == pytest.approx(1.0)


def test_icp_undoes_a_small_rigid_misalignment(truth, setup, samples):
    tau, _, wall, v, t = setup
    # 0.3° about the pipe axis' normal and 0.1 mm (half of τ): within ICP's reach.
    axis = np.asarray(truth.centreline["points"]).mean(0)
    rot = rotation_z(0.3)
    off = Similarity(1.0, rot, axis - rot @ axis + np.array([1e-4, 0, 0]))
    moved = Surface(off.apply(samples), off.apply(v), t, "mesh")
    plain = values(geometry_scores(truth, moved, wall, None, tau, icp=False))
    result = geometry_scores(truth, moved, wall, None, tau)
    fixed = values(result)
    assert plain["geometry.accuracy_median"] > 5e-5
    assert fixed["geometry.accuracy_median"] < 0.2 * plain["geometry.accuracy_median"]
    assert fixed["geometry.fscore"] > 0.99
    icp = result.metrics[0].params
    assert icp["alignment"].endswith("ICP at τ")
    assert icp["icp_rotation_deg"] == pytest.approx(0.3, abs=0.1)


def test_a_missing_quarter_of_the_wall_costs_a_quarter_of_the_recall(truth, setup, samples):
    tau, _, wall, v, t = setup
    theta = truth.theta_of(samples)
    kept = Surface(samples[(theta >= math.pi / 2)])  # 90° of 360° removed
    r = values(geometry_scores(truth, kept, wall, None, tau, icp=False))
    assert r["geometry.recall"] == pytest.approx(0.75, abs=0.03)
    assert "geometry.completeness" not in r  # an alias of recall: one number, one name
    assert r["geometry.precision"] > 0.99
    assert r["geometry.fscore"] == pytest.approx(2 * 0.75 / 1.75, abs=0.03)


def test_points_pushed_off_the_wall_lower_precision_and_sign_the_deviation(truth, setup, samples):
    tau, _, wall, v, t = setup
    near = truth.nearest_centreline_points(samples)
    tan = truth.tangent_at(truth.project_to_centreline(samples))
    radial = samples - near
    radial -= (radial * tan).sum(1, keepdims=True) * tan
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    pushed = samples.copy()
    pushed[::2] -= 3 * tau * radial[::2]  # every other point 3τ inside the wall
    r = values(geometry_scores(truth, Surface(pushed), wall, None, tau, icp=False))
    assert r["geometry.precision"] == pytest.approx(0.5, abs=0.02)
    assert r["geometry.recall"] > 0.99  # the other half still covers the wall
    assert r["geometry.deviation_min"] == pytest.approx(-3 * tau, rel=0.05)
    assert r["geometry.deviation_mean"] == pytest.approx(-1.5 * tau, rel=0.05)
    assert r["geometry.accuracy_mean"] == pytest.approx(1.5 * tau, rel=0.05)


def test_the_heatmap_shows_the_missing_quarter(truth, setup, samples):
    tau, s_range, wall, v, t = setup
    theta = truth.theta_of(samples)
    result = geometry_scores(
        truth, Surface(samples[theta >= math.pi / 2]), wall, None, tau, icp=False
    )
    grid = wall_grid(truth, result.wall, result.completeness, s_range, (20, 36))
    assert np.nanmean(grid[:, :9]) > 3 * tau  # θ in [0, 90°): far from anything
    assert np.nanmean(grid[:, 9:]) < 0.4 * tau  # points every τ/2: about τ/4 apart
    image = geometry_image(truth, result, s_range, tau)
    half = image.shape[1] // 2
    left = image[:, :half].astype(float).mean(2)
    q = left.shape[1] // 4
    assert left[:, :q].mean() > left[:, q:].mean() + 50  # bright where the wall is missing


def test_icp_never_ends_with_fewer_points_within_tau_than_it_started_with():
    """A short band of noisy rings on a cylinder: sliding along the axis and turning about
    it are unobserved, so the fit may drift; whatever it does, the transform kept leaves
    at least the share of points within τ of the wall that the given alignment had."""
    from bench.geometry import icp_refine, keep_if_closer

    rng = np.random.default_rng(3)
    r, tau = 0.01, 0.0002
    phi = rng.uniform(0, 2 * math.pi, 20000)
    x = rng.choice(np.arange(10) * 0.0005, 20000)
    radius = r + rng.normal(0, 0.0003, 20000)
    points = np.c_[x, radius * np.cos(phi), radius * np.sin(phi)]
    gx, gp = np.meshgrid(np.arange(-0.0005, 0.0051, tau / 2), np.linspace(0, 2 * math.pi, 600))
    target = np.c_[gx.ravel(), r * np.cos(gp.ravel()), r * np.sin(gp.ravel())]
    normals = np.c_[np.zeros(gp.size), np.cos(gp.ravel()), np.sin(gp.ravel())]

    def off_wall(p):  # distance to the cylinder itself
        return np.hypot(p[:, 1], p[:, 2]) - r

    move, info = icp_refine(points, target, normals, tau)
    refused = keep_if_closer(
        move, info, off_wall(points), off_wall(points @ move[:3, :3].T + move[:3, 3]), tau
    )
    kept = np.eye(4) if refused else move
    after = (np.abs(off_wall(points @ kept[:3, :3].T + kept[:3, 3])) < tau).mean()
    assert after >= info["icp_start_fitness"] - 1e-12
    assert info["icp_fitness"] == pytest.approx(after, abs=1e-12)
    assert info["icp_start_fitness"] == pytest.approx((np.abs(off_wall(points)) < tau).mean())
    assert ("icp_refused" in info) == refused
    assert np.allclose(info["icp_matrix"], kept)


def test_keep_if_closer_refuses_a_transform_that_moves_points_off_the_wall():
    from bench.geometry import keep_if_closer

    move = np.eye(4)
    move[:3, 3] = [0.001, 0, 0]
    info: dict = {}
    assert keep_if_closer(move, info, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0]), 0.5)
    assert info["icp_matrix"] == np.eye(4).tolist() and info["icp_translation_m"] == 0.0
    assert info["icp_start_fitness"] == info["icp_fitness"] == pytest.approx(2 / 3)
    assert "0.333 after ICP < 0.667 before" in info["icp_refused"]
    info = {}
    assert not keep_if_closer(move, info, np.array([1.0, 1.0]), np.array([0.0, 1.0]), 0.5)
    assert info["icp_translation_m"] == pytest.approx(0.001) and info["icp_fitness"] == 0.5


def cylinder_points(n: int, radius: float, length: float, seed: int = 0):
    """Points on a smooth cylinder about z and their outward normals."""
    rng = np.random.default_rng(seed)
    theta, z = rng.uniform(0, 2 * math.pi, n), rng.uniform(0, length, n)
    normals = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], axis=1)
    return normals * radius + np.outer(z, [0, 0, 1]), normals


def test_the_plane_step_does_not_slide_or_roll_a_smooth_cylinder():
    from bench.geometry import plane_step

    target, normals = cylinder_points(5000, 0.04, 0.6)
    # The same wall 0.1 mm off to one side: only the sideways shift is observable; the
    # slide along z and the roll about it are not, and must not be invented.
    noise = np.random.default_rng(1).normal(0, 1e-9, target.shape)
    step = plane_step(target + [1e-4, 0, 0] + noise, target, normals)
    assert step[0, 3] == pytest.approx(-1e-4, rel=0.01)
    assert abs(step[2, 3]) < 1e-7 and abs(step[1, 0]) < 1e-6
    assert np.isfinite(step).all()


def test_plane_icp_keeps_a_smooth_cylinder_in_place():
    from bench.geometry import plane_icp

    target, normals = cylinder_points(20_000, 0.04, 0.6)
    points, _ = cylinder_points(5000, 0.04, 0.6, seed=3)
    move, rmse = plane_icp(points + [0, 2e-4, 0], target, normals, 1e-3, 3, np.eye(4))
    assert move[1, 3] == pytest.approx(-2e-4, rel=0.05)
    assert abs(move[2, 3]) < 1e-5  # along the axis: unobserved, left alone
    assert rmse < 1e-3


def test_points_far_off_a_mesh_are_measured_to_its_box(setup):
    from bench.metrics.surface import FAR_DIAGONALS, point_to_mesh

    _, _, _, v, t = setup
    diagonal = float(np.linalg.norm(v.max(0) - v.min(0)))
    corner = v.max(0)
    far = corner + [2 * FAR_DIAGONALS * diagonal, 0, 0]
    near = v[:3]
    d = point_to_mesh(np.vstack([near, far, far * 1e6]), v, t)
    assert d[:3] == pytest.approx(0, abs=1e-6)  # vertices lie on the mesh
    # Within a tenth of the true distance, which is at least the box's.
    assert 2 * FAR_DIAGONALS * diagonal <= d[3] <= 2 * FAR_DIAGONALS * diagonal + diagonal
    assert d[4] >= np.linalg.norm(far * 1e6 - corner) - 1e-6 * d[4]


def test_icp_does_not_slide_a_reconstruction_along_a_smooth_pipe():
    from bench.geometry import icp_refine

    target, normals = cylinder_points(100_000, 0.04, 0.6)
    # A faceted mesh's normals lean along the axis by rounding: nearly, not exactly,
    # nothing observes the slide (Open3D's point-to-plane solve then moved a laser run
    # 2.6·10⁸ m).
    normals[:, 2] = np.random.default_rng(5).normal(0, 1e-7, len(normals))
    points, _ = cylinder_points(30_000, 0.04, 0.3, seed=4)
    move, info = icp_refine(points + [0, 0, 0.1], target, normals, tau=8e-4)
    assert np.isfinite(move).all()
    assert np.linalg.norm(move[:3, 3]) < 8e-4  # within τ: nothing observed it


RADIUS, DEPTH = 0.010, 0.003  # tiny's bore, and the water sheets below


def water_sheet(dataset, out, s0: float, s1: float) -> dict:
    """A copy of `dataset` at `out` with a flat water sheet DEPTH deep from s0 to s1; the
    sheet's centre, sideways axis, half-width and up at its middle."""
    import shutil

    from formats.layout import DATASET
    from formats.ply import write_mesh_ply

    shutil.copytree(dataset, out)
    cl = load_truth(dataset).centreline
    points, ups = np.asarray(cl["points"]), np.asarray(cl["ups"])
    tangents, s = np.asarray(cl["tangents"]), np.asarray(cl["s"])
    half = math.sqrt(RADIUS**2 - (RADIUS - DEPTH) ** 2)
    corners, across = [], []
    for at in (s0, (s0 + s1) / 2, s1):
        k = int(np.argmin(np.abs(s - at)))
        centre = points[k] - ups[k] * (RADIUS - DEPTH)  # the water's surface on the axis
        side = np.cross(tangents[k], ups[k])
        corners += [centre - side * half, centre + side * half]
        across.append({"centre": centre, "side": side, "half": half, "up": ups[k]})
    faces = np.array([[0, 2, 3], [0, 3, 1], [2, 4, 5], [2, 5, 3]])
    write_mesh_ply(out / DATASET.truth / DATASET.water, np.array(corners), faces)
    return across[1]


def test_a_point_on_standing_water_is_measured_to_the_water_not_to_the_wall_below(
    tiny_dataset, tmp_path
):
    from bench.geometry import signed_deviation

    dry_truth = load_truth(tiny_dataset)
    s_mid = float(np.median(dry_truth.centreline["s"]))
    w = water_sheet(tiny_dataset, tmp_path / "wet", s_mid - 0.004, s_mid + 0.004)
    centre, side, half, up = w["centre"], w["side"], w["half"], w["up"]
    on_water = centre + np.outer(np.linspace(-0.5, 0.5, 5), side * half)
    below = on_water - 0.0005 * up
    dry = signed_deviation(on_water, dry_truth)
    seen = signed_deviation(np.concatenate([on_water, below]), load_truth(tmp_path / "wet"))
    assert np.all(np.abs(dry) > 0.5 * DEPTH)  # the wall lies a few mm below
    assert np.abs(seen[:5]).max() < 1e-6
    assert seen[5:] == pytest.approx(0.0005, abs=1e-6)  # below the water is outside


def test_the_wall_under_standing_water_is_found_on_the_atlas_grid(tiny_dataset, tmp_path):
    """A water sheet 3 mm deep in the 20 mm pipe from s = 20 to 80 mm covers the arc
    where the wall lies below it: arccos(1 − d/r)/π of the perimeter, around the bottom."""
    from bench.score import submerged_wall

    truth = load_truth(tiny_dataset)
    s_start = truth.atlas_info["s_start_m"]
    water_sheet(tiny_dataset, tmp_path / "wet", 0.020, 0.080)
    px, width = 2000.0, 128
    shape = (int(0.1 * px), width)
    assert submerged_wall(truth, px, width, shape) is None  # a dry dataset
    mask = submerged_wall(load_truth(tmp_path / "wet"), px, width, shape)
    rows = (np.arange(shape[0]) + 0.5) / px + s_start
    inside = mask[(rows > 0.025) & (rows < 0.075)]
    expected = math.acos(1 - DEPTH / RADIUS) / math.pi
    assert inside.mean() == pytest.approx(expected, abs=0.03)
    cols = np.nonzero(inside.any(0))[0]
    assert abs(cols.mean() - width / 2) < 3  # around the bottom, θ = 180°
    assert not mask[(rows < 0.015) | (rows > 0.085)].any()
