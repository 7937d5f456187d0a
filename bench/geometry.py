"""Geometry scores of a reconstructed surface or cloud against the truth surface.

As Tanks and Temples: the reconstruction is brought onto the truth by the Sim(3) of its
camera centres, then refined by ICP with the correspondence distance at the tolerance τ
(so that only what is already within τ pulls); accuracy is reconstruction → truth,
completeness truth wall → reconstruction; precision, recall and F-score count distances
below τ. The GOM-style deviations are signed: positive outside the true wall, negative
inside (toward the centreline). A heatmap of both on the unwrapped wall (s, θ) is drawn
for the report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .metrics.surface import (
    distance_stats,
    fscore,
    mesh_area,
    point_to_mesh,
    raycasting_scene,
    sample_mesh,
)
from .metrics.trajectory import Similarity
from .truth import Truth

MAX_SAMPLES = 2_000_000  # points sampled on a reconstructed mesh, at most


@dataclass
class Surface:
    """A reconstruction: points (a cloud, or samples of a mesh) and the mesh if any."""

    points: np.ndarray
    vertices: np.ndarray | None = None
    triangles: np.ndarray | None = None
    kind: str = "point cloud"

    def moved(self, sim: Similarity) -> Surface:
        v = None if self.vertices is None else sim.apply(self.vertices)
        return Surface(sim.apply(self.points), v, self.triangles, self.kind)

    def distance_from(self, query: np.ndarray) -> np.ndarray:
        """Distance of query points to this surface (to the mesh, else the nearest point)."""
        if self.triangles is not None:
            return point_to_mesh(query, self.vertices, self.triangles)
        from scipy.spatial import cKDTree

        return cKDTree(self.points).query(query, workers=-1)[0]


def mesh_surface(vertices: np.ndarray, triangles: np.ndarray, tau: float) -> Surface:
    area = mesh_area(vertices, triangles)
    spacing = max(tau / 4, float(np.sqrt(area / MAX_SAMPLES)))
    pts = sample_mesh(vertices, triangles, spacing)
    return Surface(pts, vertices, triangles, "mesh")


def icp_refine(points: np.ndarray, target: np.ndarray, tau: float) -> tuple[np.ndarray, dict]:
    """Rigid point-to-plane ICP of points onto target points (both already roughly
    aligned), correspondences within τ; the 4×4 transform and its fitness."""
    import open3d as o3d

    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target))
    dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * tau, max_nn=30))
    result = o3d.pipelines.registration.registration_icp(
        src,
        dst,
        tau,
        np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50),
    )
    move = np.asarray(result.transformation)
    info = {
        "icp_fitness": float(result.fitness),
        "icp_rmse_m": float(result.inlier_rmse),
        "icp_rotation_deg": float(
            np.degrees(np.arccos(np.clip((np.trace(move[:3, :3]) - 1) / 2, -1, 1)))
        ),
        "icp_translation_m": float(np.linalg.norm(move[:3, 3])),
    }
    return move, info


def signed_deviation(points: np.ndarray, truth: Truth) -> np.ndarray:
    """Distance to the truth surface, signed + outside the wall, − inside it."""
    import open3d as o3d

    scene = raycasting_scene(*truth.surface())
    closest = scene.compute_closest_points(o3d.core.Tensor(np.asarray(points, np.float32)))
    near = closest["points"].numpy().astype(np.float64)
    outward = near - truth.nearest_centreline_points(near)
    sign = np.sign(np.einsum("ij,ij->i", points - near, outward))
    return sign * np.linalg.norm(points - near, axis=1)


@dataclass
class GeometryResult:
    metrics: list  # of score.Metric-like dicts (name, value, unit, params)
    wall: np.ndarray  # truth wall points
    completeness: np.ndarray  # their distance to the reconstruction
    points: np.ndarray  # reconstruction points (aligned)
    deviation: np.ndarray  # their signed distance to the truth


def geometry_scores(
    truth: Truth,
    surface: Surface,
    wall: np.ndarray,
    sim: Similarity | None,
    tau: float,
    icp: bool = True,
) -> GeometryResult:
    """geometry.* of a reconstruction: aligned by `sim` (None: as given), ICP at τ."""
    alignment = "sim3 from the trajectory" if sim is not None else "none (as given)"
    if sim is not None:
        surface = surface.moved(sim)
    params: dict = {"points": len(surface.points), "kind": surface.kind}
    if icp and len(surface.points) >= 10:
        move, info = icp_refine(surface.points, wall, tau)
        surface = surface.moved(Similarity(1.0, move[:3, :3], move[:3, 3]))
        alignment += " + ICP at τ"
        params.update(info)
    params["alignment"] = alignment
    dev = signed_deviation(surface.points, truth)
    acc = np.abs(dev)
    comp = surface.distance_from(wall)
    a, g = distance_stats(acc), distance_stats(dev)
    f = fscore(acc, comp, tau)
    tau_params = {"tau_m": tau, "alignment": alignment}
    wall_params = {"wall_points": len(wall), "alignment": alignment, "tau_m": tau}

    def m(name, value, unit, p):
        return {"name": name, "value": value, "unit": unit, "params": dict(p)}

    metrics = [
        m("geometry.accuracy_mean", a["mean"], "m", params),
        m("geometry.accuracy_median", a["median"], "m", params),
        m("geometry.accuracy_sigma", a["sigma"], "m", params),
        m("geometry.accuracy_p95", a["p95"], "m", params),
        # GOM-style report of the signed deviation from the nominal surface.
        m("geometry.deviation_mean", g["mean"], "m", {**params, "sign": "+ outside the wall"}),
        m("geometry.deviation_max", g["max"], "m", params),
        m("geometry.deviation_min", g["min"], "m", params),
        m("geometry.deviation_sigma", g["sigma"], "m", params),
        m("geometry.completeness_mean", float(comp.mean()), "m", wall_params),
        m("geometry.completeness_median", float(np.median(comp)), "m", wall_params),
        m("geometry.completeness", float((comp < tau).mean()), "1", wall_params),
        m("geometry.precision", f["precision"], "1", tau_params),
        m("geometry.recall", f["recall"], "1", tau_params),
        m("geometry.fscore", f["fscore"], "1", tau_params),
    ]
    return GeometryResult(metrics, wall, comp, surface.points, dev)


def wall_grid(truth: Truth, points: np.ndarray, values: np.ndarray, s_range, shape):
    """Mean of values binned on the unwrapped wall (rows: s, columns: θ); NaN = none."""
    s = truth.project_to_centreline(points)
    th = np.mod(truth.theta_of(points), 2 * math.pi)
    rows, cols = shape
    r = ((s - s_range[0]) / (s_range[1] - s_range[0]) * rows).astype(int)
    c = np.minimum((th / (2 * math.pi) * cols).astype(int), cols - 1)
    ok = (r >= 0) & (r < rows)
    total = np.zeros(shape)
    count = np.zeros(shape)
    np.add.at(total, (r[ok], c[ok]), values[ok])
    np.add.at(count, (r[ok], c[ok]), 1)
    with np.errstate(invalid="ignore"):
        return total / count


def write_heatmap(path: Path, truth: Truth, result: GeometryResult, s_range, tau: float) -> None:
    """Two unwrapped-wall panels side by side: completeness (truth wall → reconstruction)
    and accuracy (|deviation| of the reconstruction); 0 (dark) to 2τ (bright yellow),
    grey where there is nothing."""
    from pipeline.fileio import write_image

    from .heatmaps import heat_rgb

    perimeter = float(np.median(truth.perimeters()))
    cols = int(np.clip(perimeter / (2 * tau), 90, 720))  # cells of about 2τ: several samples each
    rows = max(10, min(2000, int(cols * (s_range[1] - s_range[0]) / perimeter)))
    panels = []
    for pts, vals in (
        (result.wall, result.completeness),
        (result.points, np.abs(result.deviation)),
    ):
        grid = wall_grid(truth, pts, vals, s_range, (rows, cols))
        panels.append(heat_rgb(grid, 2 * tau, empty=(128, 128, 128)))
    gap = np.full((rows, 8, 3), 255, np.uint8)
    write_image(path, np.concatenate([panels[0], gap, panels[1]], axis=1))
