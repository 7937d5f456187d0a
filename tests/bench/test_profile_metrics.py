"""Laser-profile metrics on analytic rings, stripes and walls."""

import math

import numpy as np
import pytest

from bench.metrics.profile import (
    axis_angle,
    extraction_errors,
    ring_size,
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


def test_the_rigid_pose_alignment_recovers_the_roll_of_a_straight_line_of_cameras():
    from scipy.spatial.transform import Rotation

    from bench.metrics.trajectory import sim3_from_poses

    n = 10
    truth = np.tile(np.eye(4), (n, 1, 1))
    truth[:, 2, 3] = np.arange(n) * 5e-4  # collinear centres along z
    move = np.eye(4)
    move[:3, :3] = Rotation.from_euler("zyx", [11, 2, -1], degrees=True).as_matrix()
    move[:3, 3] = [0.01, -0.02, 0.3]
    est = np.linalg.inv(move) @ truth  # the same cameras in another frame
    found = sim3_from_poses(est, truth, lever=0.01, with_scale=False)
    assert found.scale == 1.0
    np.testing.assert_allclose(found.rotation, move[:3, :3], atol=1e-12)
    np.testing.assert_allclose(found.translation, move[:3, 3], atol=1e-12)


def cylinder_truth(root, radius: float, n_frames: int, baseline: float, step: float):
    """A truth folder for a straight round pipe along world +z, cameras on its axis looking
    along it, and the lit ring of a laser plane `baseline` ahead of each camera."""
    from bench.truth import Truth
    from formats.centreline import centreline_json
    from formats.laser import Laser, write_stripe
    from formats.ply import write_mesh_ply

    phi = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    z = np.linspace(-0.05, 0.25, 301)
    vertices = np.array([[radius * np.cos(p), radius * np.sin(p), zz] for zz in z for p in phi])
    n = len(phi)
    faces = []
    for i in range(len(z) - 1):
        for j in range(n):
            a, b, c, d = i * n + j, i * n + (j + 1) % n, (i + 1) * n + j, (i + 1) * n + (j + 1) % n
            faces += [[a, b, d], [a, d, c]]
    (root / "stripes").mkdir(parents=True)
    write_mesh_ply(root / "surface.ply", vertices, np.array(faces))
    s = z - z[0]
    points = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    centreline = centreline_json(
        s,
        points,
        np.tile([0, 0, 1.0], (len(z), 1)),
        np.tile([0, -1.0, 0], (len(z), 1)),
        "round",
        np.full((len(z), 2), 2 * radius),
    )
    poses = np.tile(np.eye(4), (n_frames, 1, 1))
    poses[:, 2, 3] = np.arange(n_frames) * step
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    for f in range(n_frames):
        ring = np.column_stack(
            [radius * np.cos(t), radius * np.sin(t), np.full_like(t, f * step + baseline)]
        )
        pixels = np.column_stack([320 + 150 * np.cos(t), 240 + 150 * np.sin(t)])
        write_stripe(root / "stripes" / f"{f:06d}.npz", t, ring, pixels, np.ones(len(t), bool))
    truth = Truth(
        root,
        np.arange(n_frames) / 15.0,
        poses,
        centreline,
        {},
        [],
        None,
        Laser(baseline_m=baseline),
    )
    return truth, t


def test_profile_scores_of_perfect_and_of_biased_rings(tmp_path):
    """Rings triangulated exactly score zero error; rings 0.1 mm too large score a
    0.2 mm diameter error and a +0.1 mm deviation; pixels off by 0.3 px score 0.3 px."""
    from bench.outputs import PROFILE_KEYS, Profiles, Trajectory
    from bench.score import profile_metrics
    from formats.laser import Laser

    radius, n_frames, baseline, step = 0.04, 12, 0.03, 0.0005
    truth, t = cylinder_truth(tmp_path, radius, n_frames, baseline, step)
    # The run's frame: the first camera's, rolled by 30° about the axis (a collinear path).
    roll = np.array([[np.cos(0.5), -np.sin(0.5), 0], [np.sin(0.5), np.cos(0.5), 0], [0, 0, 1]])
    run_from_world = np.eye(4)
    run_from_world[:3, :3] = roll
    traj = Trajectory(np.arange(n_frames), run_from_world @ truth.poses, n_frames)

    def profiles(extra_radius: float, pixel_offset: float, laser: Laser) -> Profiles:
        r = radius + extra_radius
        ring_cam = np.column_stack([r * np.cos(t), r * np.sin(t), np.full_like(t, baseline)])
        pixels = np.column_stack(
            [320 + (150 + pixel_offset) * np.cos(t), 240 + (150 + pixel_offset) * np.sin(t)]
        )
        arrays = {
            "frame": np.arange(n_frames),
            "usable": np.ones(n_frames, bool),
            "reason": np.array([""] * n_frames),
            "offsets": np.arange(n_frames + 1) * len(t),
            "pixels": np.tile(pixels, (n_frames, 1)),
            "phi": np.tile(t, n_frames),
            "points_cam": np.tile(ring_cam, (n_frames, 1)),
            "points_world": np.concatenate(
                [ring_cam @ traj.poses[f][:3, :3].T + traj.poses[f][:3, 3] for f in range(n_frames)]
            ),
        }
        assert set(arrays) == set(PROFILE_KEYS)
        return Profiles(arrays, laser, "test")

    exact = {m.name: m for m in profile_metrics(truth, profiles(0, 0, Laser(baseline)), traj)}
    assert exact["profile.usable_fraction"].value == 1.0
    assert exact["profile.extraction_error_median"].value == pytest.approx(0, abs=1e-9)
    assert exact["profile.diameter_error"].value == pytest.approx(0, abs=1e-9)
    # The truth mesh is a 256-gon: chords lie up to r(1 − cos(π/256)) = 3 µm inside the circle.
    assert exact["profile.error_mean"].value < 4e-6
    assert exact["profile.calibration_tilt_error"].value == pytest.approx(0, abs=1e-9)
    assert "profile.calibration_offset_error" not in exact  # a plane's apex is not defined

    tilted = Laser(baseline + 1e-4, pitch_deg=0.2)
    biased = {m.name: m for m in profile_metrics(truth, profiles(1e-4, 0.3, tilted), traj)}
    assert biased["profile.extraction_error_median"].value == pytest.approx(0.3, abs=1e-3)
    assert biased["profile.diameter_error"].value == pytest.approx(2e-4, rel=1e-6)
    assert biased["profile.error_mean"].value == pytest.approx(1e-4, abs=5e-6)
    assert biased["profile.deviation_min"].value > 0  # every point outside the wall
    assert biased["profile.calibration_baseline_error"].value == pytest.approx(1e-4)
    assert biased["profile.calibration_tilt_error"].value == pytest.approx(np.radians(0.2))


def test_footprints_and_matching_of_holes_and_slots():
    from bench.metrics.profile import footprint, match_defects

    assert footprint("hole", {"diameter": 0.003}) == (0.003, 0.003)
    along, around = footprint("slot", {"length": 0.02, "width": 0.002, "orientation": np.pi / 2})
    assert along == pytest.approx(0.002) and around == pytest.approx(0.02)
    perimeter = 0.25
    hole = {"type": "hole", "diameter": 0.003}
    slot = {"type": "slot", "length": 0.02, "width": 0.002, "orientation": 0.0}
    expected = [
        {**hole, "s": 0.10, "u": 0.001, "along": 0.003, "around": 0.003},  # across θ = 0
        {**slot, "s": 0.20, "u": 0.1, "along": 0.02, "around": 0.002},
        {**hole, "s": 0.30, "u": 0.1, "along": 0.005, "around": 0.005, "diameter": 0.005},
    ]
    # Rings 0.5 mm apart crossing the first hole (chords of a 3 mm circle, across the
    # wrap of θ, each 0.1 mm long) and the slot; one stray run elsewhere.
    rings = np.arange(-1.25, 1.3, 0.5) * 1e-3
    chords = 2 * np.sqrt(1.5e-3**2 - rings**2)
    s = np.concatenate([0.10 + rings, [0.195, 0.205], [0.5]])
    u = np.concatenate([np.full(len(rings), perimeter - 0.0001), [0.1, 0.1], [0.0]])
    extent = np.concatenate([chords + 1e-4, [0.0019, 0.0021], [0.004]])
    rows = match_defects(expected, s, u, extent, perimeter, margin=0.0005)
    assert [r["found"] for r in rows] == [True, True, False]
    assert rows[0]["runs"] == len(rings)
    # Each ring against the hole's chord at its own s, the central ones (chord ≥ 80 %:
    # where the chord changes by at most 1.5 per unit of s).
    assert rows[0]["size_error"] == pytest.approx(1e-4)
    assert rows[0]["size_error_signed"] == pytest.approx(1e-4)
    assert rows[0]["rings_compared"] == int(np.sum(chords >= 0.8 * 0.003))
    assert rows[1]["measured_around"] == pytest.approx(0.0021)
    assert rows[1]["size_error"] == pytest.approx(1e-4)


def test_slot_sizes_are_compared_clear_of_its_round_ends():
    """A slot around the pipe: the rings near its round ends, where the true extent
    changes faster than a circle's chord at 80 % of its diameter, are not compared (a
    stripe's width there decides the extent); the others are, each at its own s."""
    from bench.metrics.profile import chord_around, extent_slope, match_defects

    slot = {"type": "slot", "length": 0.03, "width": 0.004, "orientation": np.pi / 2}
    rings = np.arange(-1.75, 1.8, 0.5) * 1e-3
    true = chord_around("slot", slot, rings)
    steep = extent_slope(slot, rings) > 1.5
    assert steep.tolist() == [True, True, False, False, False, False, True, True]
    extent = np.where(steep, true - 5e-4, true + 1e-4)
    expected = [{**slot, "s": 0.25, "u": 0.02, "along": 0.004, "around": 0.03}]
    (row,) = match_defects(expected, 0.25 + rings, np.full(8, 0.02), extent, 0.25, 0.0005)
    assert row["rings_compared"] == 4
    assert row["size_error"] == pytest.approx(1e-4)
    assert np.isinf(extent_slope(slot, np.array([0.003])))[0]  # a ring past it


def test_outline_chords_of_holes_and_slots():
    """What a ring crossing a hole or slot at offset x along s sees of it around the wall."""
    from bench.metrics.profile import chord_around

    x = np.array([0.0, 0.001, 0.0015, 0.002])
    np.testing.assert_allclose(
        chord_around("hole", {"diameter": 0.003}, x), [0.003, 2 * np.sqrt(1.25e-6), 0, 0]
    )
    # A slot around the pipe: its length in the middle, the round ends' chords near its sides.
    around = {"length": 0.03, "width": 0.004, "orientation": np.pi / 2}
    np.testing.assert_allclose(chord_around("slot", around, [0.0]), 0.03, rtol=1e-6)
    np.testing.assert_allclose(
        chord_around("slot", around, [0.001]), 0.026 + 2 * np.sqrt(0.002**2 - 0.001**2), rtol=1e-4
    )
    # At 45°, a ring through its middle crosses width / sin 45°, not its 19.8 mm span.
    oblique = {"length": 0.025, "width": 0.003, "orientation": np.pi / 4}
    np.testing.assert_allclose(
        chord_around("slot", oblique, [0.0, 0.003]), 0.003 / np.sin(np.pi / 4), rtol=1e-3
    )
    assert chord_around("slot", oblique, [0.02])[0] == 0.0


def test_centreline_position_is_not_rounded_to_its_samples(tmp_path):
    """Points between the centreline's samples get their own s (rings 0.5 mm apart on a
    1 mm centreline must not share one)."""
    truth, _ = cylinder_truth(tmp_path, 0.04, 2, 0.03, 0.0005)
    z0 = truth.centreline["points"][0][2]
    s = np.array([0.0123, 0.01275, 0.0131])
    wall = np.column_stack([np.full(3, 0.04), np.zeros(3), z0 + s])
    np.testing.assert_allclose(truth.project_to_centreline(wall), s, atol=1e-12)
