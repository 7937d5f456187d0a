"""The TSDF fusion's grid: it grows to hold every block the depth maps touch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formats.errors import InputError
from formats.images import write_png
from pipeline.fuse import Conf, fuse_depths, integrate, new_grid, trusted_depth

K = np.array([[100.0, 0, 100], [0, 100.0, 100], [0, 0, 1]])


def _fuse(block_count: int):
    grid = new_grid(0.01, 8, block_count)
    colour = np.full((200, 200, 3), 128, np.uint8)
    for shift in (0.0, 0.5, 1.0):  # three views of a plane at 1 m, moving sideways
        extrinsic = np.eye(4)
        extrinsic[0, 3] = -shift
        integrate(grid, np.ones((200, 200)), colour, K, extrinsic, 4.0, 3.0)
    return grid


def test_a_grid_that_must_grow_holds_the_same_surface_as_one_reserved_large():
    small, large = _fuse(10), _fuse(100_000)
    # Past its capacity Open3D's CPU grid writes out of bounds: it must never get there.
    assert small.hashmap().size() <= small.hashmap().capacity()
    assert small.hashmap().size() == large.hashmap().size() > 1000
    a = small.extract_triangle_mesh(weight_threshold=0.5).to_legacy()
    b = large.extract_triangle_mesh(weight_threshold=0.5).to_legacy()
    # The plane seen: 2 m tall, 2 m wide plus the 1 m the views moved.
    assert a.get_surface_area() == pytest.approx(6.0, rel=0.05)
    assert a.get_surface_area() == pytest.approx(b.get_surface_area(), rel=1e-6)


def test_depth_is_fused_only_as_far_as_the_stereo_error_stays_within_the_truncation():
    conf = Conf()
    # z²/(f b) · σ = truncation at the returned depth.
    z = trusted_depth(conf, voxel=0.0016, focal_px=240.0, baseline_m=0.045)
    assert z**2 / (240.0 * 0.045) * conf.disparity_sigma_px == pytest.approx(4 * 0.0016)
    assert (
        trusted_depth(conf.model_copy(update={"disparity_sigma_px": None}), 0.0016, 240, 0.045)
        == math.inf
    )


def test_more_blocks_than_open3d_can_mesh_is_a_clear_error(tmp_path, monkeypatch):
    import pipeline.fuse as fuse

    np.save(tmp_path / "a.npy", np.ones((200, 200), np.float32))
    write_png(tmp_path / "a.png", np.full((200, 200, 3), 128, np.uint8))
    record = {
        "name": "a",
        "intrinsic": K.tolist(),
        "rect_from_world": np.eye(4).tolist(),
        "baseline_m": 1.0,
    }
    monkeypatch.setattr(fuse, "_MAX_VOXELS", 1000 * 512)
    with pytest.raises(InputError, match="TSDF blocks.*raise fuse.voxel_sizes"):
        fuse_depths([record], tmp_path, Conf(voxel_sizes=0.01), 1.0, 3.0)
    monkeypatch.setattr(fuse, "_MAX_VOXELS", 10_000 * 512)
    assert fuse_depths([record], tmp_path, Conf(voxel_sizes=0.01), 1.0, 3.0).hashmap().size() > 1000


def test_a_depth_map_with_nothing_within_reach_adds_nothing():
    grid = new_grid(0.01, 8, 100)
    colour = np.full((200, 200, 3), 128, np.uint8)
    integrate(grid, np.full((200, 200), 5.0), colour, K, np.eye(4), 4.0, 3.0)
    integrate(grid, np.zeros((200, 200)), colour, K, np.eye(4), 4.0, 3.0)
    # Two depths on the border rows, as a ring view cut to its square-on part left one
    # of pvc-drain's: Open3D touches no block with them and would abort.
    edge = np.zeros((480, 480))
    edge[3:5, 378] = 0.107
    integrate(grid, edge, np.full((480, 480, 3), 128, np.uint8), K, np.eye(4), 4.0, 0.2)
    assert grid.hashmap().size() == 0


def _plane(x1: float, z: float, step: float = 0.01):
    """A flat grid mesh over x ∈ [0, x1], y ∈ [0, 1] at height z, and its vertices as
    points."""
    import open3d as o3d

    xs, ys = np.arange(0, x1 + 1e-9, step), np.arange(0, 1 + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    v = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, z)]
    n = len(ys)
    i, j = np.meshgrid(np.arange(len(xs) - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    tri = np.r_[np.c_[a, a + n, a + 1], np.c_[a + 1, a + n, a + n + 1]]
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(tri))
    return mesh, o3d.geometry.PointCloud(o3d.utility.Vector3dVector(v))


def test_oblique_depths_fill_only_where_the_square_on_surface_has_none():
    from pipeline.fuse import fill_from

    square_on = _plane(1.0, 0.0)  # the wall seen square on: x ≤ 1 m
    everything = _plane(2.0, 0.004)  # all depths: 4 mm off, twice as far along x
    mesh, cloud = fill_from(square_on, everything, gap=0.02)
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    centroids = v[t].mean(axis=1)
    # The square-on surface is kept whole; the rest only beyond it (and the gap).
    on = centroids[:, 2] == 0.0
    assert on.sum() == len(np.asarray(square_on[0].triangles))
    assert (centroids[~on, 0] > 1.0 + 0.019).all() and centroids[~on, 0].min() < 1.03
    assert mesh.get_surface_area() == pytest.approx(2.0 - 0.02, abs=0.02)
    pts = np.asarray(cloud.points)
    assert ((pts[:, 2] == 0.0) | (pts[:, 0] > 1.019)).all() and pts[:, 0].max() == 2.0


def _plane_view(shift: float, depth_at=1.0) -> tuple[np.ndarray, np.ndarray]:
    """The z-depth map of the plane z = `depth_at` seen from x = `shift`, and its extrinsic."""
    extrinsic = np.eye(4)
    extrinsic[0, 3] = -shift
    return np.full((200, 200), depth_at, np.float32), extrinsic


def test_depths_other_views_confirm_are_counted_and_a_mismatch_is_not():
    from pipeline.fuse import agreeing_views

    depth, e = _plane_view(0.0)
    depth[80:120, 80:120] = 0.7  # a mismatch: 30 % short
    others = [(*_plane_view(0.2)[:1], K, _plane_view(0.2)[1])]
    others.append((*_plane_view(-0.2)[:1], K, _plane_view(-0.2)[1]))
    counts = agreeing_views(depth, K, e, others, tolerance=0.02)
    assert (counts[80:120, 80:120] == 0).all()
    # The plane's pixels that both other views see (20 columns each side leave one view).
    cols = np.arange(30, 170)
    assert (counts[:, 30:170][:, (cols < 80) | (cols >= 120)] == 2).all()
    assert counts.max() == 2


def test_consistent_depths_drop_what_no_other_pair_confirms(tmp_path):
    from pipeline.fuse import consistent_depths

    records = []
    for k, shift in enumerate((0.0, 0.1, 0.2)):
        depth, e = _plane_view(shift)
        if k == 1:
            depth[:, :50] = 1.5  # this pair's mismatch along one side
        name = f"{k:06d}-{k + 1:06d}-ring0"
        np.save(tmp_path / f"{name}.npy", depth)
        records.append(
            {
                "name": name,
                "frame": f"{k:06d}.png",
                "partner": f"{k + 1:06d}.png",
                "intrinsic": K.tolist(),
                "rect_from_world": e.tolist(),
            }
        )
    conf = Conf(consistent_views=1, consistency_pairs=1)
    out = consistent_depths(records, tmp_path, conf)
    assert (out[records[1]["name"]][:, :50] == 0).all()
    assert (out[records[1]["name"]][:, 60:] > 0).all()
    assert (out[records[0]["name"]][:, 60:] > 0).all()


def test_the_fuse_stage_meshes_only_the_confirmed_depths(tmp_path):
    """The stage end to end on three plane views, one with a mismatched strip 30 cm
    short: without the check its strip is meshed, with it the mesh is the plane alone."""
    import json

    from pipeline import fuse

    dense = tmp_path / "dense"
    (dense / "depth").mkdir(parents=True)
    records = []
    for k, shift in enumerate((0.0, 0.1, 0.2)):
        # Off the voxel grid: a plane on voxel centres leaves Open3D no sign change to
        # take surface points from.
        depth, e = _plane_view(shift, depth_at=1.003)
        if k == 1:
            depth[:, :60] = 0.703
        name = f"{k:06d}-{k + 1:06d}-ring0"
        np.save(dense / "depth" / f"{name}.npy", depth)
        write_png(dense / "depth" / f"{name}.png", np.full((200, 200, 3), 128, np.uint8))
        records.append(
            {
                "name": name,
                "frame": f"{k:06d}.png",
                "partner": f"{k + 1:06d}.png",
                "valid_fraction": 1.0,
                "baseline_m": 0.1,
                "intrinsic": K.tolist(),
                "rect_from_world": e.tolist(),
            }
        )
    (dense / "depths.json").write_text(json.dumps({"z_range_m": [0.1, 3.0], "depths": records}))
    inspection = tmp_path / "inspection.json"
    inspection.write_text(json.dumps({"section": "round", "diameter_m": 2.5, "frame_rate_hz": 1}))
    inputs = {"dense": dense, "inspection": inspection}

    def near_depths(conf):
        out = tmp_path / f"run{conf.consistent_views}"
        out.mkdir()
        fuse.main(conf, inputs, out)
        record = json.loads((out / "mesh.json").read_text())
        assert record["consistent_views"] == conf.consistent_views
        import open3d as o3d

        z = np.asarray(o3d.io.read_triangle_mesh(str(out / "mesh.ply")).vertices)[:, 2]
        return np.mean(np.abs(z - 0.703) < 0.05), np.mean(np.abs(z - 1.003) < 0.05)

    plain = Conf(voxel_sizes=0.004, disparity_sigma_px=None, min_weight=0.5)  # one view enough
    strip_before, plane_before = near_depths(plain)
    strip_after, plane_after = near_depths(plain.model_copy(update={"consistent_views": 1}))
    assert strip_before > 0.05 and plane_before > 0.5
    assert strip_after == 0.0 and plane_after > 0.95


def test_a_surface_voxel_is_kept_only_where_its_weight_exceeds_min_weight():
    """Open3D's threshold is strict: at min_weight 1 a surface seen by one depth map is
    dropped, one seen by two is kept (docs/panoramic.md says so)."""
    from pipeline.fuse import surface

    colour = np.full((200, 200, 3), 128, np.uint8)
    for seen, kept_at_1 in ((1, False), (2, True)):
        grid = new_grid(0.01, 8, 1000)
        for _ in range(seen):  # off the voxel centres, so the surface has points
            integrate(grid, np.full((200, 200), 1.003), colour, K, np.eye(4), 4.0, 3.0)
        assert len(surface(grid, 0.5)[0].triangles) > 1000
        assert (len(surface(grid, 1.0)[0].triangles) > 1000) == kept_at_1
