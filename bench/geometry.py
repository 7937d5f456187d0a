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

from dataclasses import dataclass

import numpy as np

from .catalogue import Metric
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
    aligned), correspondences within τ; the 4×4 transform and its fitness.

    A fit that ends with fewer correspondences within τ than it started with is refused
    (identity kept, `icp_refused` says so): on a near-cylinder, sliding along the axis and
    turning about it are unobserved, and point-to-plane steps can drift along them until
    the points leave the target."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target))
    dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * tau, max_nn=30))
    start = reg.evaluate_registration(src, dst, tau, np.eye(4))
    result = reg.registration_icp(
        src,
        dst,
        tau,
        np.eye(4),
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(max_iteration=50),
    )
    refused = result.fitness < start.fitness
    move = np.eye(4) if refused else np.asarray(result.transformation)
    info = {
        "icp_fitness": float(start.fitness if refused else result.fitness),
        "icp_rmse_m": float(start.inlier_rmse if refused else result.inlier_rmse),
        "icp_start_fitness": float(start.fitness),
        "icp_rotation_deg": float(
            np.degrees(np.arccos(np.clip((np.trace(move[:3, :3]) - 1) / 2, -1, 1)))
        ),
        "icp_translation_m": float(np.linalg.norm(move[:3, 3])),
    }
    if refused:
        info["icp_refused"] = (
            f"fitness {result.fitness:.3f} after ICP < {start.fitness:.3f} before: kept as aligned"
        )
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
    metrics: list[Metric]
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

    def m(name, value, p):
        return Metric(name, value, dict(p))

    metrics = [
        m("geometry.accuracy_mean", a["mean"], params),
        m("geometry.accuracy_median", a["median"], params),
        m("geometry.accuracy_sigma", a["sigma"], params),
        m("geometry.accuracy_p95", a["p95"], params),
        # GOM-style report of the signed deviation from the nominal surface.
        m("geometry.deviation_mean", g["mean"], {**params, "sign": "+ outside the wall"}),
        m("geometry.deviation_max", g["max"], params),
        m("geometry.deviation_min", g["min"], params),
        m("geometry.deviation_sigma", g["sigma"], params),
        m("geometry.completeness_mean", float(comp.mean()), wall_params),
        m("geometry.completeness_median", float(np.median(comp)), wall_params),
        m("geometry.precision", f["precision"], tau_params),
        # Completeness at τ (the share of the wall within τ); `geometry.completeness` is
        # its alias in the catalogue.
        m("geometry.recall", f["recall"], {**tau_params, "wall_points": len(wall)}),
        m("geometry.fscore", f["fscore"], tau_params),
    ]
    return GeometryResult(metrics, wall, comp, surface.points, dev)
