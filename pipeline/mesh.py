"""Stage: a surface from the SfM points, as 001 compares with Metashape's mesh.

Points are oriented toward the cameras that saw them, meshed by screened Poisson
reconstruction, and the surface is kept only where points support it (low Poisson
density and triangles far from every point are removed): like a photogrammetry mesh, it
has holes where the images gave no features.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pycolmap
from pydantic import Field

from formats.files import write_json
from formats.layout import RUN
from formats.ply import write_open3d

from .colmap_model import read_model
from .stage import Produced, StageConf

log = logging.getLogger(__name__)

NAME = "mesh"
INPUTS = {"sparse": Produced(RUN.sparse)}
OUTPUTS = (RUN.mesh_record, RUN.mesh)


class Conf(StageConf):
    """depth: Poisson octree depth; density_quantile: the least supported share of the
    surface removed; max_gap_spacings: triangles further than this many point spacings
    from every point are removed."""

    depth: int = Field(9, ge=4, le=12)
    density_quantile: float = Field(0.05, ge=0, lt=1)
    max_gap_spacings: float = Field(3.0, gt=0)


confs = {"poisson-trimmed": Conf()}


def oriented_points(rec: pycolmap.Reconstruction) -> tuple[np.ndarray, np.ndarray]:
    """SfM points with normals pointing at the mean position of the cameras that saw them."""
    centres = {i: rec.images[i].projection_center() for i in rec.reg_image_ids()}
    pts, normals = [], []
    for p in rec.points3D.values():
        seen = [centres[el.image_id] for el in p.track.elements if el.image_id in centres]
        if not seen:
            continue
        d = np.mean(seen, axis=0) - p.xyz
        pts.append(p.xyz)
        normals.append(d / max(np.linalg.norm(d), 1e-12))
    return np.array(pts).reshape(-1, 3), np.array(normals).reshape(-1, 3)


def surface_from_points(points: np.ndarray, normals: np.ndarray, conf: Conf):
    """Trimmed Poisson surface (an Open3D TriangleMesh) of oriented points."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.normals = o3d.utility.Vector3dVector(normals)
    # One thread: PoissonRecon's threaded splatting crashes now and then (a segfault in
    # 1 of 15 `tiny` runs here; isl-org/Open3D#6828), and one thread also makes the
    # surface the same from run to run.
    mesh, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        pcd, depth=conf.depth, linear_fit=True, n_threads=1
    )
    density = np.asarray(density)
    mesh.remove_vertices_by_mask(density < np.quantile(density, conf.density_quantile))
    # Poisson closes holes; keep only triangles near the points that support them.
    spacing = float(np.median(np.asarray(pcd.compute_nearest_neighbor_distance())))
    centres = np.asarray(mesh.vertices)[np.asarray(mesh.triangles)].mean(axis=1)
    gap = np.asarray(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(centres)).compute_point_cloud_distance(
            pcd
        )
    )
    mesh.remove_triangles_by_mask(gap > conf.max_gap_spacings * spacing)
    mesh.remove_unreferenced_vertices()
    return mesh, spacing


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    record = out_dir / RUN.mesh_record
    (out_dir / RUN.mesh).unlink(missing_ok=True)  # an earlier run's
    points, normals = oriented_points(read_model(inputs["sparse"]))
    if len(points) < 50:
        log.warning("mesh: only %d points; no surface", len(points))
        write_json(record, {"points": len(points), "area_m2": 0.0})
        return record
    mesh, spacing = surface_from_points(points, normals, conf)
    write_open3d(out_dir / RUN.mesh, mesh)
    area = float(mesh.get_surface_area())
    write_json(
        record,
        {
            "points": len(points),
            "point_spacing_m": spacing,
            "triangles": len(mesh.triangles),
            "area_m2": area,
        },
    )
    log.info(
        "mesh: %d triangles, %.1f mm² from %d points", len(mesh.triangles), area * 1e6, len(points)
    )
    return record
