"""Stage: the depth maps fused into a TSDF, and the mesh with vertex colours from it.

Open3D's tensor `VoxelBlockGrid` holds the truncated signed distance, weight and colour
of the voxels near the surface (the legacy ScalableTSDFVolume returned empty meshes in
this Open3D wheel). The voxel size and truncation follow the pipe's size from
inspection.json. Writes `mesh.ply` (marching cubes, coloured), `dense.ply` (the
surface points of the grid) and `mesh.json` (area, counts).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
from pydantic import Field

from formats.errors import InputError
from formats.files import read_json_object, write_json
from formats.images import read_png
from formats.layout import DATASET, RUN
from formats.observed import read_inspection
from formats.ply import write_open3d

from .stage import Observed, Produced, StageConf

log = logging.getLogger(__name__)

NAME = "fuse"
INPUTS = {"dense": Produced("dense"), "inspection": Observed(DATASET.inspection)}
OUTPUTS = (RUN.mesh, RUN.dense, RUN.mesh_record)


class Conf(StageConf):
    """voxel_sizes: voxel edge per pipe size; trunc_voxels: TSDF truncation;
    block_resolution: voxels per block edge; min_weight: a surface voxel is kept where
    its weight, one for each depth map that saw it, exceeds this. disparity_sigma_px:
    the stereo's disparity error; each depth map is fused only out to the depth where that error
    reaches the truncation, z = sqrt(truncation · f · baseline / σ), since farther depths
    scatter beyond the band a TSDF averages over (None: to the dense stage's range).
    square_on_deg: the surface comes first from the depths within this angle of their
    view's axis along the baseline (the view's x), where the wall is seen square on; the
    depths seen more obliquely, foreshortened (and, from a stitched 360° camera, shifted
    along the baseline by the seam's parallax), only fill where that surface has none
    within `fill_voxels` (None: every depth alike). consistent_views: keep a depth only
    where at least this many depth maps of other stereo pairs (the `consistency_pairs`
    nearest pairs either side, views facing within 60°) put the same point within
    `consistency` of its depth, as multi-view stereo's geometric consistency does (0:
    off); a mismatch of one pair is seldom repeated by another."""

    voxel_sizes: float = Field(0.004, gt=0)
    trunc_voxels: float = Field(4, gt=0)
    block_resolution: int = Field(8, ge=1)
    # Open3D keeps voxels whose weight (one per depth map) exceeds this: 1 keeps those at
    # least two maps saw. 1, not 2: on the 000 presets that raised F (brick-well 0.9949 →
    # 0.9953, square-well 0.9937 → 0.9963, cement-reducer 0.50 → 0.61, pvc-drain 0.35 →
    # 0.42) except with the stitched camera (square-well 0.980 → 0.971: its parallax
    # puts single views' depths off the wall); precision is 0.004-0.08 lower.
    min_weight: float = Field(1.0, ge=0)
    disparity_sigma_px: float | None = Field(0.5, gt=0)
    square_on_deg: float | None = Field(None, gt=0, lt=90)
    fill_voxels: float = Field(8.0, gt=0)
    consistent_views: int = Field(0, ge=0)
    consistency: float = Field(0.02, gt=0, lt=1)
    consistency_pairs: int = Field(3, ge=1)


# Open3D's CPU marching cubes indexes the grid's voxels in 32 bits: with more blocks than
# this (at 8³ voxels a block) it writes out of bounds; refuse instead of crashing.
_MAX_VOXELS = 2**31 // 12


confs = {
    "tsdf": Conf(),
    # With the dense stage's ring of views (90° along the path): the oblique parts fill
    # holes only, 8 voxels (twice the truncation) clear of the square-on surface.
    "tsdf-square-on-first": Conf(square_on_deg=30.0, fill_voxels=8.0),
    # The same, with only the depths another pair confirms; as that already asks for two
    # views, a voxel one depth map saw is kept. Same depth maps, F against
    # tsdf-square-on-first (2026-12-24, one run each): brick-well 0.988 / 0.987, stitched
    # square-well 0.945 / 0.900, cement-reducer 0.800 / 0.802, pvc-drain 0.512 / 0.499.
    # Within 1 %, not 2 %: on the flattened ring's depth maps (2026-12-24, same SfM) F
    # brick-well 0.986 → 0.991, square-well 0.946 → 0.960, reducer 0.942 → 0.942, the
    # silt-filmed drain 0.791 → 0.817 (precision up 0.003-0.06, recall down ≤ 0.016).
    "tsdf-confirmed": Conf(
        square_on_deg=30.0, fill_voxels=8.0, consistent_views=1, consistency=0.01, min_weight=0.5
    ),
}


def new_grid(voxel: float, block_resolution: int, block_count: int):
    import open3d as o3d
    import open3d.core as o3c

    return o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"),
        attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
        attr_channels=((1), (1), (3)),
        voxel_size=voxel,
        block_resolution=block_resolution,
        block_count=block_count,
        device=o3c.Device("CPU:0"),
    )


def reserve_blocks(grid, new_blocks: int) -> None:
    """Make room for ``new_blocks`` more blocks. Open3D's CPU grid does not grow by itself:
    past its capacity `integrate` writes beyond the hash map's buffers (cement-reducer's
    fuse stage crashed with a segfault at 50,000 reserved blocks)."""
    hashmap = grid.hashmap()
    need = hashmap.size() + new_blocks
    if need > hashmap.capacity():
        hashmap.reserve(max(2 * hashmap.capacity(), need + need // 2))


def integrate(
    grid,
    depth: np.ndarray,
    colour: np.ndarray,
    K: np.ndarray,
    extrinsic: np.ndarray,
    trunc: float,
    depth_max: float,
) -> None:
    """One depth map (m, 0 = none) seen by a camera with rect_from_world `extrinsic`;
    one with no depth inside `depth_max`, or whose depths touch no block, adds nothing
    (Open3D would abort on it)."""
    import open3d as o3d
    import open3d.core as o3c

    if not np.any((depth > 0) & (depth <= depth_max)):
        return

    d = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(depth, np.float32)))
    c = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(colour, np.float32) / 255.0))
    k = o3c.Tensor(np.asarray(K, np.float64))
    e = o3c.Tensor(np.asarray(extrinsic, np.float64))
    try:
        blocks = grid.compute_unique_block_coordinates(
            d, k, e, 1.0, float(depth_max), trunc_voxel_multiplier=float(trunc)
        )
    except RuntimeError as exc:
        # A few depths on the image's border touch no block either (Open3D skips them).
        if "No block is touched" not in str(exc):
            raise
        return
    reserve_blocks(grid, int(blocks.shape[0]))
    grid.integrate(
        blocks, d, c, k, k, e, 1.0, float(depth_max), trunc_voxel_multiplier=float(trunc)
    )


def view_points(depth: np.ndarray, K: np.ndarray, rect_from_world: np.ndarray):
    """(rows, cols, world points) of a z-depth map's pixels with a depth."""
    v, u = np.nonzero(depth > 0)
    z = depth[v, u].astype(np.float64)
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    rotation, t = rect_from_world[:3, :3], rect_from_world[:3, 3]
    return v, u, (cam - t) @ rotation


def agreeing_views(
    depth: np.ndarray, K: np.ndarray, rect_from_world: np.ndarray, others, tolerance: float
) -> np.ndarray:
    """For each pixel of `depth` (z-depth, 0 = none), how many of the depth maps `others`
    ((depth, K, rect_from_world) each) see its point at their pixel within `tolerance`
    (relative) of the depth it has in their view."""
    v, u, world = view_points(depth, K, rect_from_world)
    counts = np.zeros(len(v), np.int16)
    for d_j, K_j, e_j in others:
        p = world @ e_j[:3, :3].T + e_j[:3, 3]
        z = p[:, 2]
        ahead = z > 1e-9
        safe = np.where(ahead, z, 1.0)
        cols = np.rint(K_j[0, 0] * p[:, 0] / safe + K_j[0, 2])
        rows = np.rint(K_j[1, 1] * p[:, 1] / safe + K_j[1, 2])
        h, w = d_j.shape
        inside = np.flatnonzero(ahead & (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h))
        seen = d_j[rows[inside].astype(int), cols[inside].astype(int)]
        agree = (seen > 0) & (np.abs(seen - z[inside]) <= tolerance * z[inside])
        counts[inside[agree]] += 1
    out = np.zeros(depth.shape, np.int16)
    out[v, u] = counts
    return out


def consistent_depths(records: list[dict], depth_dir: Path, conf: Conf) -> dict[str, np.ndarray]:
    """Each depth map of `records` with the depths that too few other pairs confirm
    removed (Conf.consistent_views)."""
    depths = {r["name"]: np.load(depth_dir / f"{r['name']}.npy") for r in records}
    cams = {r["name"]: (np.array(r["intrinsic"]), np.array(r["rect_from_world"])) for r in records}
    pairs: dict[tuple, list[dict]] = {}
    for r in records:
        pairs.setdefault((r["frame"], r["partner"]), []).append(r)
    in_pair = list(pairs.values())
    out = {}
    for k, pair in enumerate(in_pair):
        lo, hi = max(0, k - conf.consistency_pairs), k + conf.consistency_pairs + 1
        nearby = [q for j, other in enumerate(in_pair[lo:hi], lo) if j != k for q in other]
        for r in pair:
            K, e = cams[r["name"]]
            # Views whose axes lie within 60°: the others look at another part of the wall.
            near = [q for q in nearby if cams[q["name"]][1][2, :3] @ e[2, :3] > 0.5]
            others = [(depths[q["name"]], *cams[q["name"]]) for q in near]
            counts = agreeing_views(depths[r["name"]], K, e, others, conf.consistency)
            kept = counts >= conf.consistent_views
            out[r["name"]] = np.where(kept, depths[r["name"]], 0.0).astype(np.float32)
    kept = sum(int((d > 0).sum()) for d in out.values())
    total = sum(int((d > 0).sum()) for d in depths.values())
    log.info("fuse: %d of %d depths confirmed by other pairs' maps", kept, total)
    return out


def trusted_depth(conf: Conf, voxel: float, focal_px: float, baseline_m: float) -> float:
    """The depth (m) out to which a stereo pair's depth error stays within the truncation."""
    if conf.disparity_sigma_px is None:
        return math.inf
    return math.sqrt(conf.trunc_voxels * voxel * focal_px * baseline_m / conf.disparity_sigma_px)


def fuse_depths(
    records: list[dict],
    depth_dir: Path,
    conf: Conf,
    size: float,
    depth_max: float,
    within_deg: float | None = None,
    filtered: dict[str, np.ndarray] | None = None,
):
    """The TSDF grid of every depth map in `records` (depths.json entries); with
    `within_deg`, of their depths within that angle of the view's axis along x only;
    `filtered`: the depth maps to use instead of the files (by name)."""
    voxel = conf.voxel_sizes * size
    # A first reservation; `integrate` grows it as the depth maps need.
    grid = new_grid(voxel, conf.block_resolution, 50000)
    for r in records:
        if filtered is not None:
            depth = filtered[r["name"]]
        else:
            depth = np.load(depth_dir / f"{r['name']}.npy")
        colour = read_png(depth_dir / f"{r['name']}.png")
        K = np.array(r["intrinsic"])
        if within_deg is not None:
            off = np.abs(np.arange(depth.shape[1]) - K[0, 2]) > K[0, 0] * math.tan(
                math.radians(within_deg)
            )
            depth = np.where(off[None, :], 0.0, depth).astype(np.float32)
        reach = trusted_depth(conf, voxel, float(K[0, 0]), float(r.get("baseline_m", math.inf)))
        integrate(
            grid,
            depth,
            colour,
            K,
            np.array(r["rect_from_world"]),
            conf.trunc_voxels,
            min(depth_max, reach),
        )
        if grid.hashmap().size() * conf.block_resolution**3 > _MAX_VOXELS:
            raise InputError(
                f"{depth_dir}: the depth maps touch {grid.hashmap().size()} TSDF blocks, more "
                "than Open3D's marching cubes can index; raise fuse.voxel_sizes "
                f"(now {conf.voxel_sizes}) or lower fuse.disparity_sigma_px"
            )
    return grid


def surface(grid, min_weight: float):
    """(mesh, surface points) of a grid, as Open3D legacy geometry."""
    return (
        grid.extract_triangle_mesh(weight_threshold=min_weight).to_legacy(),
        grid.extract_point_cloud(weight_threshold=min_weight).to_legacy(),
    )


def fill_from(first, rest, gap: float):
    """`first` (mesh, points) with what of `rest` lies farther than `gap` from its
    vertices: the triangles (by centroid) and points of `rest` where `first` has none."""
    from scipy.spatial import cKDTree

    mesh, cloud = first
    extra_mesh, extra_cloud = rest
    if len(mesh.vertices) == 0:
        return rest
    tree = cKDTree(np.asarray(mesh.vertices))
    v, t = np.asarray(extra_mesh.vertices), np.asarray(extra_mesh.triangles)
    near = tree.query(v[t].mean(axis=1), distance_upper_bound=gap)[0] < gap
    extra_mesh.remove_triangles_by_mask(near)
    extra_mesh.remove_unreferenced_vertices()
    far = tree.query(np.asarray(extra_cloud.points), distance_upper_bound=gap)[0] >= gap
    return mesh + extra_mesh, cloud + extra_cloud.select_by_index(np.flatnonzero(far))


def fused_surface(fuse_args: tuple, conf: Conf, gap: float, filtered=None):
    """(mesh, points) of the depth maps: in one pass, or with `square_on_deg` the
    square-on depths' surface filled from every depth's where it has none within `gap`."""
    mesh, cloud = surface(fuse_depths(*fuse_args, filtered=filtered), conf.min_weight)
    if conf.square_on_deg is None:
        return mesh, cloud
    square_on = fuse_depths(*fuse_args, conf.square_on_deg, filtered=filtered)
    return fill_from(surface(square_on, conf.min_weight), (mesh, cloud), gap)


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    mesh_path = out_dir / RUN.mesh
    dense = inputs["dense"]
    size = read_inspection(inputs["inspection"]).size
    info = read_json_object(dense / "depths.json", "the dense stage's depths.json")
    records = [r for r in info["depths"] if r["valid_fraction"] > 0]
    if not records:
        raise InputError(f"{dense}/depths.json: no depth map holds any depth; nothing to fuse")
    depth_dir = Path(dense) / "depth"
    fuse_args = (records, depth_dir, conf, size, info["z_range_m"][1])
    gap = conf.fill_voxels * conf.voxel_sizes * size
    filtered = None
    if conf.consistent_views > 0:
        filtered = consistent_depths(records, depth_dir, conf)
    mesh, cloud = fused_surface(fuse_args, conf, gap, filtered)
    if len(mesh.triangles) == 0:
        raise InputError(f"{dense}: the fused depth maps gave no surface (too few agree)")
    write_open3d(mesh_path, mesh)
    write_open3d(out_dir / RUN.dense, cloud)
    area = float(mesh.get_surface_area())
    write_json(
        out_dir / RUN.mesh_record,
        {
            "path": info.get("path", "cpu-sgbm") + "+tsdf",
            "depth_maps": len(records),
            "voxel_m": conf.voxel_sizes * size,
            "square_on_deg": conf.square_on_deg,
            "consistent_views": conf.consistent_views,
            "consistency": conf.consistency,
            "min_weight": conf.min_weight,
            "triangles": len(mesh.triangles),
            "points": len(cloud.points),
            "area_m2": area,
        },
    )
    log.info("fuse: %d depth maps, %d triangles, %.3f m²", len(records), len(mesh.triangles), area)
    return mesh_path
