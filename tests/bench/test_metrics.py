"""Metrics on inputs with known answers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from bench.metrics import panorama as pm
from bench.metrics.surface import distance_stats, fscore, mesh_area, point_to_mesh
from bench.metrics.trajectory import Similarity, ate_rmse, rpe_per_metre, sim3_from_poses, umeyama


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def test_umeyama_recovers_a_similarity_and_ate_is_the_noise():
    rng = np.random.default_rng(0)
    truth = np.cumsum(rng.normal(0, 0.01, (200, 3)), axis=0)
    rot, t, s = rotation([1, 2, 3], 0.7), np.array([0.3, -1.0, 2.0]), 0.37
    noise = rng.normal(0, 1e-4, truth.shape)
    estimate = (truth @ rot.T) * s + t  # estimate = s R truth + t
    sim = umeyama(estimate + noise, truth)
    assert sim.scale == pytest.approx(1 / s, rel=1e-3)
    assert np.allclose(sim.rotation, rot.T, atol=1e-3)
    err, _ = ate_rmse(estimate + noise, truth, with_scale=True)
    assert err == pytest.approx(np.sqrt(3) * 1e-4 / s, rel=0.15)
    rigid, _ = ate_rmse(truth @ rot.T + t, truth, with_scale=False)
    assert rigid < 1e-9


def test_rpe_per_metre_measures_scale_drift():
    n = 101
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.linspace(0, 1, n)  # 1 m straight
    assert rpe_per_metre(poses, poses, 0.1) == pytest.approx(0.0, abs=1e-12)
    stretched = poses.copy()
    stretched[:, 0, 3] *= 1.02
    assert rpe_per_metre(stretched, poses, 0.1) == pytest.approx(0.02, rel=1e-6)


def test_point_to_mesh_fscore_and_areas():
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    pts = np.array([[0.5, 0.5, 0.001], [0.2, 0.7, -0.003], [0.5, 0.5, 0.02]])
    d = point_to_mesh(pts, verts, tris)
    assert d == pytest.approx([0.001, 0.003, 0.02], abs=1e-6)
    f = fscore(d, np.array([0.001, 0.002]), tau=0.005)
    assert f["precision"] == pytest.approx(2 / 3) and f["recall"] == 1.0
    assert f["fscore"] == pytest.approx(0.8)
    assert distance_stats(d)["max"] == pytest.approx(0.02, abs=1e-6)
    assert mesh_area(verts, tris) == pytest.approx(1.0)


def _about(axis: np.ndarray, deg: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = math.radians(deg)
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * k @ k


def test_sim3_from_poses_fixes_the_roll_that_collinear_centres_leave_free():
    """Cameras on a straight line (a robot's steps, a straight pipe): the centres alone
    leave the turn about the line free; the orientations fix it."""
    rng = np.random.default_rng(0)
    n = 30
    true = np.repeat(np.eye(4)[None], n, 0)
    true[:, :3, 3] = np.c_[np.linspace(0, 0.04, n), np.zeros(n), np.zeros(n)]
    for k in range(n):  # looking along +x with a little wobble
        true[k, :3, :3] = _about(rng.normal(size=3), rng.normal(0, 2)) @ _about([0, 1, 0], 90)
    # The estimate: the truth seen through the inverse of a similarity with an 11° roll.
    move = Similarity(1.7, _about([1, 0.1, 0], 11) @ _about([0, 0, 1], 30), np.r_[0.1, -0.2, 0.3])
    inv_r = move.rotation.T
    est = true.copy()
    est[:, :3, 3] = (true[:, :3, 3] - move.translation) @ inv_r.T / move.scale
    est[:, :3, :3] = inv_r @ true[:, :3, :3]
    found = sim3_from_poses(est, true, lever=0.01)
    assert found.scale == pytest.approx(1.7, rel=1e-9)
    assert np.allclose(found.rotation, move.rotation, atol=1e-9)
    assert np.allclose(found.apply(est[:, :3, 3]), true[:, :3, 3], atol=1e-12)
    # Noise on the centres only: the roll still comes from the axes.
    noisy = est.copy()
    noisy[:, :3, 3] += rng.normal(0, 1e-5, (n, 3))
    roll = sim3_from_poses(noisy, true, lever=0.01).rotation @ move.rotation.T
    assert math.degrees(math.acos(min(1.0, (np.trace(roll) - 1) / 2))) < 0.2


def textured(rows, cols, seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((rows, cols)).astype(np.float32), (0, 0), 2.0)
    return pm.normalise_local(img, 8.0)


def test_global_shift_finds_s_and_theta_with_wrap():
    atlas = textured(600, 300)
    pano = pm.aligned_atlas(atlas, (170, 280), (200, 300))  # columns wrap past the seam
    row, col, peak = pm.global_shift(pano, atlas)
    assert (row, col) == (170, 280) and peak > 0.99
    # A panorama hanging over the atlas end still registers.
    over = pm.aligned_atlas(atlas, (500, 40), (200, 300))
    mask = np.zeros_like(over, bool)
    mask[:100] = True
    over = np.where(mask, over, 0)
    assert pm.global_shift(over, atlas)[:2] == (500, 40)


def test_coverage_of_a_known_partial_panorama():
    covered = np.zeros((100, 50), bool)
    covered[:, :25] = True  # half the wall around
    on_atlas = pm.placed_on_atlas(covered, (300, 40), (1000, 50))
    assert on_atlas.sum() == covered.sum()
    assert on_atlas[300:400].mean() == pytest.approx(0.5)
    assert on_atlas[300, 40] and on_atlas[300, 14] and not on_atlas[300, 20]


def test_displacement_field_of_a_known_stretch():
    """A panorama stretched 1 % along s: displacement grows 1 px every 100 px."""
    atlas = textured(800, 400, seed=3)
    h = 600
    src_rows = (np.arange(h, dtype=np.float32) / 1.01)[:, None].repeat(400, 1)
    cols = np.arange(400, dtype=np.float32)[None].repeat(h, 0)
    pano = cv2.remap(atlas, cols, src_rows, cv2.INTER_LINEAR)
    mask = np.ones((h, 400), bool)
    disp = pm.patch_displacements(pano, mask, atlas[:h], patch=48, stride=40, search=8)
    assert len(disp.rows) > 50
    # d_row (atlas − pano position) = -0.01·row, minus its median.
    expected = -0.01 * disp.rows
    expected -= np.median(expected)
    assert np.abs(disp.d_row - expected).max() < 0.25
    assert np.abs(disp.d_col).max() < 0.25
    assert pm.ncc(pano, pano, mask) == pytest.approx(1.0)


def test_median_filter_drops_a_lone_mismatch_but_keeps_a_smooth_field():
    rows, cols = np.meshgrid(np.arange(16, 640, 32.0), np.arange(16, 320, 32.0), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel()
    d_row = 0.002 * rows  # a slow stretch along s
    d_col = np.zeros_like(rows)
    d_row[50], d_col[50] = 9.0, -7.0  # one patch matched the wrong texture
    disp = pm.Displacements(rows, cols, d_row.copy(), d_col.copy(), np.ones_like(rows))
    out = pm.median_filtered(disp, stride=32, width=320, k=3)
    assert abs(out.d_row[50] - 0.002 * rows[50]) < 0.1 and abs(out.d_col[50]) < 1e-9
    assert np.abs(np.delete(out.d_row - 0.002 * rows, 50)).max() < 0.1
