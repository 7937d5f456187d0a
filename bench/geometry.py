"""Geometry scores of a reconstructed surface or cloud against the truth surface.

As Tanks and Temples: the reconstruction is brought onto the truth by the Sim(3) of its
camera poses, then refined by ICP coarse to fine, ending with correspondences within the
tolerance τ (so that only what is already within τ pulls); accuracy is reconstruction → truth,
completeness truth wall → reconstruction; precision, recall and F-score count distances
below τ. The GOM-style deviations are signed: positive outside the true wall, negative
inside (toward the centreline). A heatmap of both on the unwrapped wall (s, θ) is drawn
for the report.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formats.threads import held_to
from sim.motion import so3_exp

from .catalogue import Metric
from .metrics.surface import (
    closest_points,
    distance_stats,
    fscore,
    point_to_mesh,
    raycasting_scene,
    sample_triangles,
)
from .metrics.trajectory import Similarity
from .truth import Truth

# Points the distances are measured on, per surface, at most (sampled sparser beyond):
# a share within τ then has a standard error ≤ 0.0005. Every distance is to the other
# surface itself (a mesh, or the truth mesh), so the samples' spacing biases none.
SCORE_SAMPLES = 1_000_000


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

        return cKDTree(self.points).query(query, workers=held_to(-1))[0]


def mesh_surface(vertices: np.ndarray, triangles: np.ndarray, tau: float) -> Surface:
    # τ/2 apart as Tanks and Temples' τ/2 grid (at most SCORE_SAMPLES): the F-score on
    # `tiny` within 0.005 of τ/4's.
    pts, _ = sample_triangles(vertices, triangles, tau / 2, most=SCORE_SAMPLES)
    return Surface(pts, vertices, triangles, "mesh")


# ICP as Tanks and Temples refines its alignment, coarse to fine — (voxel, correspondence
# distance, iterations, kind, reconstruction points), lengths in τ — ending on the τ/2
# grid. The reconstruction is thinned to the τ/2 voxel grid and a seeded draw of it moves
# (six unknowns need no more: on copper-15mm's 1 M samples, 50 k in the coarse rounds and
# 200 k in the last ended within 0.004 of the fitness of 200 k throughout, in half the
# time); the target is the truth sampled about τ/2 apart with its triangles' normals,
# thinned to the coarser grids for the first rounds. The coarse rounds are point to
# point: point-to-plane steps drift on a near-cylinder (6–9° about the pipe's axis and up
# to 1.5 mm along it over 40 iterations on `tiny`, the fitness unchanged). The last round
# is point to plane, a few steps, on the truth's exact normals: point to point against a
# τ/2-sampled target is biased by the samples' spacing (on stainless-80mm, τ/2 = 0.4 mm,
# it made the laser rings' GOM mean 0.042 mm instead of 0.035 mm).
ICP_ROUNDS = (
    (2.0, 4.0, 30, "point", 50_000),
    (1.0, 2.0, 30, "point", 50_000),
    (0.5, 1.0, 3, "plane", 200_000),
)
ICP_RELATIVE_CHANGE = 1e-5  # stop a round when fitness and RMSE change less than this
ICP_TARGET_SAMPLES = 2_000_000  # truth points ICP pulls toward, at most


def icp_refine(
    points: np.ndarray, target: np.ndarray, normals: np.ndarray, tau: float, seed: int = 0
) -> tuple[np.ndarray, dict]:
    """Rigid ICP of points onto truth samples `target` (with their surface `normals`, both
    already roughly aligned) in the rounds of ICP_ROUNDS: the 4×4 transform and what it
    used. Whether to keep it is `keep_if_closer`'s call."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    vectors = o3d.utility.Vector3dVector
    src = np.asarray(o3d.geometry.PointCloud(vectors(points)).voxel_down_sample(tau / 2).points)
    # One seeded order: each round moves the first of it (the coarse rounds' draw nested
    # in the last's).
    src = src[np.random.default_rng(seed).permutation(len(src))[: max(r[4] for r in ICP_ROUNDS)]]
    move, rmse = np.eye(4), 0.0
    for voxel, distance, iterations, kind, n in ICP_ROUNDS:
        if kind == "plane":
            move, rmse = plane_icp(src[:n], target, normals, distance * tau, iterations, move)
            continue
        dst = o3d.geometry.PointCloud(vectors(target)).voxel_down_sample(voxel * tau)
        result = reg.registration_icp(
            o3d.geometry.PointCloud(vectors(src[:n])),
            dst,
            distance * tau,
            move,
            reg.TransformationEstimationPointToPoint(),
            reg.ICPConvergenceCriteria(ICP_RELATIVE_CHANGE, ICP_RELATIVE_CHANGE, iterations),
        )
        move, rmse = np.asarray(result.transformation), float(result.inlier_rmse)
    return move, {
        "icp_rmse_m": rmse,  # the last round's correspondences
        # voxel, distance (τ), iterations, kind, reconstruction points
        "icp_rounds": [list(r) for r in ICP_ROUNDS],
        "icp_points": [min(n, len(src)), len(target)],
        "icp_seed": seed,
    }


# The last round's solve leaves out the directions the residuals hardly observe — below
# this share of the best-observed one, rotations scaled by the cloud's radius — as
# degeneracy-aware ICP does (Zhang, Kaess and Singh 2016): on a straight pipe, the slide
# along the axis and the roll about it. Open3D's point-to-plane solve has no such guard
# and once moved a laser run 2.6·10⁸ m along the axis of a smooth stainless pipe.
DEGENERATE_SHARE = 1e-3


def plane_icp(
    points: np.ndarray,
    target: np.ndarray,
    normals: np.ndarray,
    distance: float,
    iterations: int,
    move: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Point-to-plane ICP of points onto target (with its normals) from `move`, pairing
    each point with its nearest target within `distance`: the 4×4 transform and the
    pairs' RMS distance."""
    from scipy.spatial import cKDTree

    tree, rmse = cKDTree(target), 0.0
    for _ in range(iterations):
        p = points @ move[:3, :3].T + move[:3, 3]
        d, idx = tree.query(p, distance_upper_bound=distance, workers=held_to(-1))
        paired = np.isfinite(d)
        if paired.sum() < 6:
            break
        rmse = float(np.sqrt(np.mean(d[paired] ** 2)))
        move = plane_step(p[paired], target[idx[paired]], normals[idx[paired]]) @ move
    return move, rmse


def plane_step(p: np.ndarray, q: np.ndarray, n: np.ndarray) -> np.ndarray:
    """One linearised point-to-plane step (points p onto planes through q with normals
    n) as a 4×4 transform, rotating about the points' centroid, with no motion along
    directions whose information is below DEGENERATE_SHARE of the largest."""
    centre = p.mean(axis=0)
    arm = p - centre
    radius = max(float(np.sqrt(np.mean(np.sum(arm**2, axis=1)))), 1e-12)
    jac = np.hstack([np.cross(arm / radius, n), n])  # d residual / (rotation·radius, shift)
    residual = np.einsum("ij,ij->i", n, p - q)
    info, basis = np.linalg.eigh(jac.T @ jac)
    kept = info > DEGENERATE_SHARE * info.max()
    grad = basis[:, kept].T @ (jac.T @ residual)
    x = -basis[:, kept] @ (grad / info[kept])
    rotation = so3_exp(x[:3] / radius)
    step = np.eye(4)
    step[:3, :3] = rotation
    step[:3, 3] = centre - rotation @ centre + x[3:]
    return step


def keep_if_closer(move: np.ndarray, info: dict, before, after, tau: float) -> bool:
    """Refuse the ICP transform (identity kept; `icp_refused` says so) where it leaves a
    smaller share of the reconstruction within τ of the truth surface than the alignment
    it was given (`before`/`after`: distances to the truth): on a near-cylinder, sliding
    along the axis and turning about it are unobserved, and ICP can drift along them.
    Records the transform and both shares (`icp_start_fitness`, `icp_fitness`) in info."""
    start = float((np.abs(before) < tau).mean()) if len(before) else 0.0
    end = float((np.abs(after) < tau).mean()) if len(after) else 0.0
    refused = end < start
    if refused:
        info["icp_refused"] = (
            f"share within τ {end:.3f} after ICP < {start:.3f} before: kept as aligned"
        )
        move = np.eye(4)
    rotation = np.clip((np.trace(move[:3, :3]) - 1) / 2, -1, 1)
    info.update(
        icp_start_fitness=start,
        icp_fitness=start if refused else end,
        icp_rotation_deg=float(np.degrees(np.arccos(rotation))),
        icp_translation_m=float(np.linalg.norm(move[:3, 3])),
        icp_matrix=move.tolist(),
    )
    return refused


def signed_deviation(points: np.ndarray, truth: Truth) -> np.ndarray:
    """Distance to the truth surface the camera sees (the wall, and standing water's
    surface where there is any), signed + outside the wall (or below the water), − inside."""
    near, distance = closest_points(points, *truth.seen_surface())
    outward = near - truth.nearest_centreline_points(near)
    return np.sign(np.einsum("ij,ij->i", points - near, outward)) * distance


def truth_normals(truth: Truth, points: np.ndarray) -> np.ndarray:
    """The truth surface's normal at its point closest to each of `points`."""
    import open3d as o3d

    scene = raycasting_scene(*truth.surface())
    query = o3d.core.Tensor(np.asarray(points, np.float32))
    return scene.compute_closest_points(query)["primitive_normals"].numpy().astype(np.float64)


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
    target: tuple[np.ndarray, np.ndarray] | None = None,
) -> GeometryResult:
    """geometry.* of a reconstruction: aligned by `sim` (None: as given), ICP at τ onto
    `target` (truth points along the stretch the reconstruction covers, and their
    normals; default: the wall); and geometry_unrefined.*, the same before ICP, so a user
    sees what the refinement moved."""
    alignment = "sim3 from the trajectory" if sim is not None else "none (as given)"
    params: dict = {"points": len(surface.points), "kind": surface.kind}
    if sim is not None:
        surface = surface.moved(sim)
        params["alignment_matrix"] = sim.matrix().tolist()
    unrefined: list[Metric] = []
    dev, comp = _distances(truth, surface, wall)
    if icp and len(surface.points) >= 10:
        if target is None:
            target = wall, truth_normals(truth, wall)
        unrefined = _unrefined_metrics(dev, comp, tau, {"alignment": alignment, "tau_m": tau})
        move, info = icp_refine(surface.points, *target, tau)
        refined = surface.moved(Similarity(1.0, move[:3, :3], move[:3, 3]))
        refined_dev = signed_deviation(refined.points, truth)
        if not keep_if_closer(move, info, dev, refined_dev, tau):
            surface, dev, comp = refined, refined_dev, refined.distance_from(wall)
        alignment += " + ICP at τ"
        params.update(info)
    params["alignment"] = alignment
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
