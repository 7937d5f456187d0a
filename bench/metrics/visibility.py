"""The wall a video's frames imaged: the most of it a panorama made from them could cover.

A point of the true wall is seen when it falls inside some frame's image (the true
camera at the true pose, a fisheye's image circle included) and no wall lies between it
and the camera. A forward-looking videoscope never images the wall beside its first
position, so the footage itself caps a panorama's coverage of the traversed wall below 1;
the share of the seen wall a panorama covers separates that cap from what a method lost.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim.camera_models import CameraModel, project_inside

# Frames looked through, at most (evenly strided, the first and last included): the
# probe moves a fraction of the image circle between them.
SEEN_FRAMES = 300
# A point hides behind the wall where a ray reaches a surface short of it by more than
# this (float32 rays: 10 µm plus 1e-4 of the distance).
HIDDEN_ABS_M, HIDDEN_REL = 1e-5, 1e-4

Cast = Callable[[np.ndarray, np.ndarray], np.ndarray]


def frames_to_check(n: int, most: int = SEEN_FRAMES) -> np.ndarray:
    """Indices of at most `most` of n frames, evenly strided, first and last included."""
    if n <= 0:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, n - 1, min(n, most)).round().astype(int))


def mesh_caster(vertices: np.ndarray, triangles: np.ndarray) -> Cast:
    """cast(origins (K, 3), unit dirs (K, 3)) -> distance to the first triangle (inf: none)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(vertices, np.float32)),
        o3d.core.Tensor(np.asarray(triangles, np.uint32)),
    )

    def cast(origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        rays = np.concatenate([np.broadcast_to(origins, dirs.shape), dirs], 1)
        hits = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
        return hits["t_hit"].numpy().astype(np.float64)

    return cast


def seen_points(
    points: np.ndarray, world_from_cam: np.ndarray, camera: CameraModel, cast: Cast
) -> np.ndarray:
    """Whether each wall point (K, 3) is imaged unoccluded by some camera pose (N, 4, 4)."""
    seen = np.zeros(len(points), dtype=bool)
    for pose in world_from_cam:
        todo = np.flatnonzero(~seen)
        if not len(todo):
            break
        rot, centre = pose[:3, :3], pose[:3, 3]
        _, inside = project_inside(camera, (points[todo] - centre) @ rot)
        todo = todo[inside]
        if not len(todo):
            continue
        to = points[todo] - centre
        dist = np.linalg.norm(to, axis=1)
        t = cast(centre, to / dist[:, None])
        seen[todo[t >= dist * (1 - HIDDEN_REL) - HIDDEN_ABS_M]] = True
    return seen


def block_fraction(
    rows: np.ndarray, cols: np.ndarray, values: np.ndarray, shape: tuple[int, int], block: int
) -> np.ndarray:
    """The mean of `values` over the points in each block × block cell of a grid of
    `shape`, spread back to the grid; 1 in cells without points (nothing says unseen)."""
    cells = (-(-shape[0] // block), -(-shape[1] // block))
    keep = (rows >= 0) & (rows < shape[0]) & (cols >= 0) & (cols < shape[1])
    flat = np.ravel_multi_index((rows[keep] // block, cols[keep] // block), cells)
    count = np.bincount(flat, minlength=cells[0] * cells[1])
    total = np.bincount(flat, weights=values[keep].astype(float), minlength=count.size)
    frac = np.where(count > 0, total / np.maximum(count, 1), 1.0).reshape(cells)
    return np.repeat(np.repeat(frac, block, 0), block, 1)[: shape[0], : shape[1]]


def covered_share_of_seen(covered: np.ndarray, seen_fraction: np.ndarray) -> float:
    """The share of the seen wall (cells weighted by how much of each was seen) covered."""
    total = float(seen_fraction.sum())
    return float((covered * seen_fraction).sum() / total) if total > 0 else float("nan")
