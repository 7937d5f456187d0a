"""bench.metrics.visibility on analytic cases: a straight tube seen by a forward fisheye."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bench.metrics import visibility
from bench.truth import ScoreError, _image_circle, load_truth
from sim.camera_models import CameraModel

R = 0.01  # tube radius (m)


def tube(length: float, cap_at: float | None = None, n: int = 256, rings: int = 200):
    """A tube of radius R along +z from z = 0, optionally closed by a disc at `cap_at`."""
    phi = 2 * math.pi * np.arange(n) / n
    z = np.linspace(0, length, rings)
    verts = np.stack(
        [np.tile(R * np.cos(phi), rings), np.tile(R * np.sin(phi), rings), np.repeat(z, n)], 1
    )
    i, j = np.meshgrid(np.arange(rings - 1), np.arange(n), indexing="ij")
    a, b = i * n + j, i * n + (j + 1) % n
    tris = np.concatenate([np.stack([a, b, a + n], -1), np.stack([b, b + n, a + n], -1)])
    tris = tris.reshape(-1, 3)
    if cap_at is not None:
        centre = len(verts)
        ring = np.stack([1.01 * R * np.cos(phi), 1.01 * R * np.sin(phi), np.full(n, cap_at)], 1)
        verts = np.concatenate([verts, [[0, 0, cap_at]], ring])
        fan = [[centre, centre + 1 + k, centre + 1 + (k + 1) % n] for k in range(n)]
        tris = np.concatenate([tris, fan])
    return verts, tris


def fisheye(fov_deg: float, size: int = 256) -> CameraModel:
    half = math.radians(fov_deg) / 2
    f = (size / 2) / half
    params = (f, f, size / 2, size / 2, 0.0, 0.0, 0.0, 0.0)
    return CameraModel("OPENCV_FISHEYE", size, size, params, half)


def wall_points(z: np.ndarray, phi: float = 0.3) -> np.ndarray:
    z = np.asarray(z, float)
    return np.stack([R * np.cos(phi) * np.ones_like(z), R * np.sin(phi) * np.ones_like(z), z], 1)


def at(z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[2, 3] = z
    return pose[None]


def test_a_forward_fisheye_misses_the_wall_beside_it_and_sees_it_ahead():
    cast = visibility.mesh_caster(*tube(0.1))
    # A 120° fisheye on the axis sees the wall from z = R / tan(60°) = 5.77 mm ahead on.
    edge = R / math.tan(math.radians(60))
    z = np.array([0.0, 0.5 * edge, 0.97 * edge, 1.03 * edge, 2 * edge, 0.08])
    seen = visibility.seen_points(wall_points(z), at(0.0), fisheye(120), cast)
    assert seen.tolist() == [False, False, False, True, True, True]
    # A pose 2 mm further back sees the wall just inside the first one's circle.
    both = np.concatenate([at(0.0), at(-0.002)])
    seen = visibility.seen_points(wall_points(z), both, fisheye(120), cast)
    assert seen.tolist() == [False, False, True, True, True, True]
    behind = visibility.seen_points(wall_points([0.035]), at(0.04), fisheye(120), cast)
    assert not behind.any()


def test_the_wall_behind_an_obstacle_is_hidden():
    cast = visibility.mesh_caster(*tube(0.1, cap_at=0.05))
    z = np.array([0.03, 0.045, 0.055, 0.09])
    seen = visibility.seen_points(wall_points(z), at(0.0), fisheye(120), cast)
    assert seen.tolist() == [True, True, False, False]


def test_a_360_camera_sees_the_wall_all_round_it():
    cast = visibility.mesh_caster(*tube(0.1))
    camera = CameraModel("EQUIRECTANGULAR", 512, 256, (512.0, 256.0))
    z = np.array([0.0, 0.02, 0.05])
    seen = visibility.seen_points(wall_points(z), at(0.02), camera, cast)
    assert seen.all()


def test_frames_to_check_strides_evenly_with_the_ends():
    assert visibility.frames_to_check(5, most=10).tolist() == [0, 1, 2, 3, 4]
    picked = visibility.frames_to_check(1000, most=300)
    assert len(picked) == 300 and picked[0] == 0 and picked[-1] == 999
    assert visibility.frames_to_check(0).size == 0


def test_block_fraction_averages_points_per_cell_and_counts_empty_cells_seen():
    rows = np.array([0, 0, 1, 1, 3, -1])
    cols = np.array([0, 1, 0, 1, 3, 0])
    values = np.array([1, 0, 0, 0, 0, 1], bool)
    frac = visibility.block_fraction(rows, cols, values, (4, 5), block=2)
    assert frac.shape == (4, 5)
    assert frac[:2, :2] == pytest.approx(np.full((2, 2), 0.25))
    assert frac[2:, 2:4] == pytest.approx(np.zeros((2, 2)))  # (3, 3) unseen
    assert frac[0, 4] == 1.0 and frac[2, 0] == 1.0  # no points there


def test_covered_share_of_seen_weights_cells_by_how_much_was_seen():
    covered = np.array([[True, False], [True, True]])
    seen = np.array([[1.0, 0.0], [0.5, 0.5]])
    assert visibility.covered_share_of_seen(covered, seen) == pytest.approx(1.0)
    assert visibility.covered_share_of_seen(~covered, seen) == pytest.approx(0.0)
    assert math.isnan(visibility.covered_share_of_seen(covered, np.zeros((2, 2))))


def test_the_truth_knows_the_fisheyes_image_circle(tiny_dataset):
    assert load_truth(tiny_dataset).max_theta == pytest.approx(math.radians(75))  # 150° lens
    camera = {"model": "OPENCV_FISHEYE", "fov": 2.0, "params": None}
    assert _image_circle({"probe": {"camera": camera}}, Path("m.json")) == pytest.approx(1.0)
    given = {**camera, "params": [100.0] * 8}  # a lens given by its params: its own limit
    assert _image_circle({"probe": {"camera": given}}, Path("m.json")) == math.pi
    assert _image_circle(None, Path("m.json")) == math.pi  # datasets made before
    bad = {"probe": {"camera": {**camera, "fov": "wide"}}}
    with pytest.raises(ScoreError, match=r"m.json: resolved.probe.camera.fov: expected"):
        _image_circle(bad, Path("m.json"))
