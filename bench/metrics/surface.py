"""Surface metrics: distances between point sets and meshes, coverage, F-score, areas.

Accuracy is reconstruction → truth, completeness is truth → reconstruction (Tanks and
Temples); precision, recall and F-score count distances within a tolerance τ.
Open3D's RaycastingScene gives point-to-mesh distances (unsigned: its sign is unreliable
inside an open pipe).
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)


def raycasting_scene(vertices: np.ndarray, triangles: np.ndarray):
    """Open3D's RaycastingScene of a triangle mesh (distances, closest points)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(vertices, np.float32)),
        o3d.core.Tensor(np.asarray(triangles, np.uint32)),
    )
    return scene


# Points this many bounding-box diagonals or more from a mesh are measured to its box:
# Open3D's closest-point search visits nearly every triangle for such points (150 µs a
# point 1 km from a 0.6 m pipe against 1.5 µs near it; a run ICP had thrown 2.6·10⁸ m
# away took hours), and the box's distance is within a tenth of the mesh's there.
FAR_DIAGONALS = 10


def closest_points(
    points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The closest point of a triangle mesh to each point, and the distance to it (for
    points FAR_DIAGONALS box diagonals away, the closest point of its bounding box)."""
    import open3d as o3d

    points = np.asarray(points, np.float64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    closest = np.clip(points, lo, hi)
    far = np.linalg.norm(points - closest, axis=1) >= FAR_DIAGONALS * np.linalg.norm(hi - lo)
    if (~far).any():
        query = o3d.core.Tensor(np.asarray(points[~far], np.float32))
        hits = raycasting_scene(vertices, triangles).compute_closest_points(query)
        closest[~far] = hits["points"].numpy()
    return closest, np.linalg.norm(points - closest, axis=1)


def point_to_mesh(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unsigned distance of each point to a triangle mesh."""
    return closest_points(points, vertices, triangles)[1]


MAX_SAMPLES = 5_000_000  # points on one mesh; more is asked only of a whole long pipe


def sample_triangles(
    vertices: np.ndarray,
    triangles: np.ndarray,
    spacing: float,
    seed: int = 0,
    most: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points spread uniformly over a mesh, about one per spacing² (area-weighted), and the
    triangle each lies on. At most `most` (then evenly sparser, as asked: a share of
    distances within τ needs no more), else at most MAX_SAMPLES (said in the log)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    wanted = max(1, int(areas.sum() / spacing**2))
    n = min(wanted, most or MAX_SAMPLES)
    if most is None and n < wanted:
        log.warning("sampling %.3g points at most of the %.3g asked for", n, wanted)
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(areas), n, p=areas / areas.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return a[tri] + u[:, None] * (b - a)[tri] + v[:, None] * (c - a)[tri], tri


def sample_mesh(vertices: np.ndarray, triangles: np.ndarray, spacing: float, seed: int = 0):
    """Points spread uniformly over a mesh, about one per spacing² (area-weighted)."""
    return sample_triangles(vertices, triangles, spacing, seed)[0]


def triangle_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit normal of each triangle (the winding's side)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def mesh_area(vertices: np.ndarray, triangles: np.ndarray) -> float:
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def distance_stats(d: np.ndarray) -> dict[str, float]:
    """Mean, median, sigma, 95th percentile, max and min of distances (GOM reports four)."""
    if len(d) == 0:
        return {}
    return {
        "mean": float(d.mean()),
        "median": float(np.median(d)),
        "sigma": float(d.std()),
        "p95": float(np.percentile(d, 95)),
        "max": float(d.max()),
        "min": float(d.min()),
    }


def fscore(accuracy_d: np.ndarray, completeness_d: np.ndarray, tau: float) -> dict[str, float]:
    """Precision, recall and F-score at tolerance τ."""
    p = float((accuracy_d < tau).mean()) if len(accuracy_d) else 0.0
    r = float((completeness_d < tau).mean()) if len(completeness_d) else 0.0
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return {"precision": p, "recall": r, "fscore": f}
