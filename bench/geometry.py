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
    # τ/2 apart: finer than Tanks and Temples' τ voxel grid, a quarter of the samples (and
    # of the distance queries) of τ/4, the F-score within 0.005 of it on `tiny`.
    spacing = max(tau / 2, float(np.sqrt(area / MAX_SAMPLES)))
    pts = sample_mesh(vertices, triangles, spacing)
    return Surface(pts, vertices, triangles, "mesh")


# ICP as Tanks and Temples refines its alignment: both clouds thinned to voxel grids,
# coarse to fine — (voxel, correspondence distance, iterations, kind), lengths in τ —
# ending on the τ/2 grid. On `tiny` (950 k mesh samples) this costs ~3 s instead of 93 s
# for the same fitness. The coarse rounds are point to point: point-to-plane steps drift
# on a near-cylinder (6–9° about the pipe's axis and up to 1.5 mm along it over 40
# iterations on `tiny`, the fitness unchanged). The last round is point to plane, a few
# steps: point to point against a τ/2-sampled target is biased by the samples' spacing
# (on stainless-80mm, τ/2 = 0.4 mm, it made the laser rings' GOM mean 0.042 mm instead
# of 0.035 mm).
ICP_ROUNDS = ((2.0, 4.0, 30, "point"), (1.0, 2.0, 30, "point"), (0.5, 1.0, 3, "plane"))
ICP_RELATIVE_CHANGE = 1e-5  # stop a round when fitness and RMSE change less than this


def icp_refine(points: np.ndarray, target: np.ndarray, tau: float) -> tuple[np.ndarray, dict]:
    """Rigid ICP of points onto target points (both already roughly aligned) in the rounds
    of ICP_ROUNDS; the 4×4 transform and its fitness at τ on the last round's grid.

    A fit that ends with fewer correspondences within τ than it started with is refused
    (identity kept, `icp_refused` says so): on a near-cylinder, sliding along the axis and
    turning about it are unobserved, and point-to-plane steps can drift along them until
    the points leave the target."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    grids = _voxel_grids(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)),
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target)),
        sorted({r[0] * tau for r in ICP_ROUNDS}),
    )
    move = np.eye(4)
    for voxel, distance, iterations, kind in ICP_ROUNDS:
        src, dst = grids[voxel * tau]
        if kind == "plane":
            search = o3d.geometry.KDTreeSearchParamHybrid(radius=2 * tau, max_nn=10)
            dst.estimate_normals(search)
            estimation = reg.TransformationEstimationPointToPlane()
        else:
            estimation = reg.TransformationEstimationPointToPoint()
        result = reg.registration_icp(
            src,
            dst,
            distance * tau,
            move,
            estimation,
            reg.ICPConvergenceCriteria(ICP_RELATIVE_CHANGE, ICP_RELATIVE_CHANGE, iterations),
        )
        move = np.asarray(result.transformation)
    start = reg.evaluate_registration(src, dst, tau, np.eye(4))
    # The last round matched within τ: its result is the fitness at τ of where it ended.
    end = result if distance == 1.0 else reg.evaluate_registration(src, dst, tau, move)
    refused = end.fitness < start.fitness
    if refused:
        move = np.eye(4)
    kept = start if refused else end
    info = {
        "icp_fitness": float(kept.fitness),
        "icp_rmse_m": float(kept.inlier_rmse),
        "icp_start_fitness": float(start.fitness),
        "icp_rotation_deg": float(
            np.degrees(np.arccos(np.clip((np.trace(move[:3, :3]) - 1) / 2, -1, 1)))
        ),
        "icp_translation_m": float(np.linalg.norm(move[:3, 3])),
        "icp_matrix": move.tolist(),
        "icp_rounds": [list(r) for r in ICP_ROUNDS],  # voxel, distance (τ), iterations, kind
        "icp_points": [len(src.points), len(dst.points)],
    }
    if refused:
        info["icp_refused"] = (
            f"fitness {end.fitness:.3f} after ICP < {start.fitness:.3f} before: kept as aligned"
        )
    return move, info


def _voxel_grids(src, dst, voxels: list[float]) -> dict[float, tuple]:
    """Both clouds on each voxel grid, finest first, each coarser grid thinned from the
    one before (a tenth of the cost of thinning the dense clouds every time)."""
    out = {}
    for v in voxels:
        src, dst = src.voxel_down_sample(v), dst.voxel_down_sample(v)
        out[v] = (src, dst)
    return out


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
    target: np.ndarray | None = None,
) -> GeometryResult:
    """geometry.* of a reconstruction: aligned by `sim` (None: as given), ICP at τ onto
    `target` (truth points along the stretch the reconstruction covers; default: the
    wall); and geometry_unrefined.*, the same before ICP, so a user sees what the
    refinement moved."""
    alignment = "sim3 from the trajectory" if sim is not None else "none (as given)"
    params: dict = {"points": len(surface.points), "kind": surface.kind}
    if sim is not None:
        surface = surface.moved(sim)
        params["alignment_matrix"] = sim.matrix().tolist()
    unrefined: list[Metric] = []
    if icp and len(surface.points) >= 10:
        dev, comp = _distances(truth, surface, wall)
        unrefined = _unrefined_metrics(dev, comp, tau, {"alignment": alignment, "tau_m": tau})
        move, info = icp_refine(surface.points, wall if target is None else target, tau)
        surface = surface.moved(Similarity(1.0, move[:3, :3], move[:3, 3]))
        alignment += " + ICP at τ"
        params.update(info)
    params["alignment"] = alignment
    dev, comp = _distances(truth, surface, wall)
    acc = np.abs(dev)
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
    return GeometryResult(metrics + unrefined, wall, comp, surface.points, dev)


def _distances(truth: Truth, surface: Surface, wall: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed deviation of the reconstruction from the truth, and the wall's distance to it."""
    return signed_deviation(surface.points, truth), surface.distance_from(wall)


def _unrefined_metrics(dev: np.ndarray, comp: np.ndarray, tau: float, params: dict) -> list:
    acc = np.abs(dev)
    f = fscore(acc, comp, tau)
    values = {
        "accuracy_mean": float(acc.mean()),
        "accuracy_median": float(np.median(acc)),
        "completeness_median": float(np.median(comp)),
        **f,
    }
    return [Metric(f"geometry_unrefined.{k}", values[k], dict(params)) for k in UNREFINED]


# geometry_unrefined.*: these statistics before ICP (bench/catalogue.py holds their text).
UNREFINED = (
    "accuracy_mean",
    "accuracy_median",
    "completeness_median",
    "precision",
    "recall",
    "fscore",
)
