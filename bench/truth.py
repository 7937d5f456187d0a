"""A dataset's truth/, loaded for scoring."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formats.centreline import read_centreline
from formats.errors import BoreBenchError, InputError
from formats.files import read_json_object
from formats.grid import read_grid
from formats.images import read_png
from formats.laser import read_laser
from formats.layout import DATASET
from formats.names import frame_name
from formats.observed import camera_from_json
from formats.threads import held_to
from formats.tum import read_tum
from sim.atlas import fraction_of_theta


class ScoreError(BoreBenchError):
    """Something given to `borebench score` that cannot be scored; one line."""


@dataclass
class Truth:
    root: Path
    times: np.ndarray
    poses: np.ndarray  # world_from_cam per video frame
    centreline: dict
    atlas_info: dict
    defects: list[dict]
    tolerance_m: float | None = None  # the scene spec's `tolerance`
    laser: Any | None = None  # formats.laser.Laser the renderer used, where the probe has one
    ovality: float = 0.0  # the scene's (Dmax - Dmin) / D of round sections
    camera: dict | None = None  # the camera the frames were rendered with (COLMAP dict)
    nominal_camera: dict | None = None  # observed/camera.json, to show what calibrating did
    max_theta: float = math.pi  # the true fisheye's image circle (half its field of view)
    _tree: object = field(default=None, repr=False, compare=False)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def section(self) -> str:
        return self.centreline["section"]

    def perimeters(self) -> np.ndarray:
        c = self.centreline
        if c["section"] == "round":
            return math.pi * np.array(c["diameters"])
        return 2 * (np.array(c["widths"]) + np.array(c["heights"]))

    def sizes(self) -> np.ndarray:
        c = self.centreline
        if c["section"] == "round":
            return np.array(c["diameters"])
        return np.maximum(np.array(c["widths"]), np.array(c["heights"]))

    def _nearest_sample(self, points: np.ndarray) -> np.ndarray:
        from scipy.spatial import cKDTree

        if self._tree is None:
            self._tree = cKDTree(np.asarray(self.centreline["points"]))
        return self._tree.query(np.atleast_2d(points), workers=held_to(-1))[1]

    def nearest_centreline_points(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(self.centreline["points"])[self._nearest_sample(points)]

    def tolerance(self) -> float:
        """τ of the geometry scores: the scene's own, else 1 % of the pipe's size."""
        return self.tolerance_m or 0.01 * float(np.median(self.sizes()))

    def project_to_centreline(self, points: np.ndarray) -> np.ndarray:
        """s of the centreline point nearest each point: the nearest sample's s plus the
        offset along its tangent (held within the neighbouring samples), so s is not
        rounded to the centreline's sampling (1 mm: rings 0.5 mm apart would share s)."""
        grid = np.asarray(self.centreline["s"])
        i = self._nearest_sample(points)
        c = np.asarray(self.centreline["points"])[i]
        t = np.asarray(self.centreline["tangents"])[i]
        along = ((np.atleast_2d(points) - c) * t).sum(1)
        lo = grid[np.maximum(i - 1, 0)]
        hi = grid[np.minimum(i + 1, len(grid) - 1)]
        return np.clip(grid[i] + along, lo, hi)

    def theta_of(self, points: np.ndarray) -> np.ndarray:
        """θ of wall points: from the top, clockwise looking along +s, in [0, 2π)."""
        i = self._nearest_sample(points)
        c = np.asarray(self.centreline["points"])[i]
        t = np.asarray(self.centreline["tangents"])[i]
        up = np.asarray(self.centreline["ups"])[i]
        d = np.atleast_2d(points) - c
        right = np.cross(t, up)
        return np.mod(np.arctan2((d * right).sum(1), (d * up).sum(1)), 2 * math.pi)

    def fraction_of(self, points: np.ndarray) -> np.ndarray:
        """Atlas column (perimeter fraction from the top) of wall points."""
        theta = self.theta_of(points)
        if self.section == "round":
            return fraction_of_theta("round", theta, 0.0, 0.0)
        i = self._nearest_sample(points)
        c = self.centreline
        return fraction_of_theta("box", theta, np.array(c["widths"])[i], np.array(c["heights"])[i])

    def tangent_at(self, s: np.ndarray) -> np.ndarray:
        tan = np.asarray(self.centreline["tangents"])
        grid = np.asarray(self.centreline["s"])
        out = np.stack([np.interp(s, grid, tan[:, k]) for k in range(3)], -1)
        return out / np.linalg.norm(out, axis=-1, keepdims=True)

    def stripe(self, frame: int) -> dict[str, np.ndarray] | None:
        """The lit curve of a video frame (formats.laser), None where the truth has none."""
        from formats.laser import read_stripe

        path = self.root / DATASET.stripes / frame_name(frame, ".npz")
        if not path.is_file():
            return None
        try:
            return read_stripe(path)
        except InputError as exc:
            raise ScoreError(str(exc)) from None

    def lit_points(self) -> np.ndarray:
        """Every frame's lit curve on the wall (world, m); empty without a laser."""
        rings = [self.stripe(i) for i in range(len(self.poses))] if self.laser else []
        points = [r["points"] for r in rings if r is not None]
        points = np.concatenate(points) if points else np.zeros((0, 3))
        return points[np.isfinite(points).all(1)]

    def atlas(self) -> np.ndarray:
        return read_png(self.root / DATASET.atlas)

    def surface(self) -> tuple[np.ndarray, np.ndarray]:
        """The truth mesh (vertices, triangles), read once."""
        if "surface" not in self._cache:
            import open3d as o3d

            mesh = o3d.io.read_triangle_mesh(str(self.root / DATASET.surface))
            self._cache["surface"] = (np.asarray(mesh.vertices), np.asarray(mesh.triangles))
        return self._cache["surface"]

    def seen_surface(self) -> tuple[np.ndarray, np.ndarray]:
        """What the camera can see of the scene: the wall and, where the dataset has
        standing water, the water's surface (a point reconstructed on the water is a true
        point of the scene, not a wall point 10 mm off); read once."""
        if "seen_surface" not in self._cache:
            vertices, triangles = self.surface()
            if self.water() is not None:
                wv, wt = self.water()
                triangles = np.concatenate([triangles, wt + len(vertices)])
                vertices = np.concatenate([vertices, wv])
            self._cache["seen_surface"] = (vertices, triangles)
        return self._cache["seen_surface"]

    def water(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Standing water's surface (vertices, triangles), or None where there is none."""
        if "water" not in self._cache:
            path, mesh = self.root / DATASET.water, None
            if path.is_file():
                import open3d as o3d

                m = o3d.io.read_triangle_mesh(str(path))
                mesh = (np.asarray(m.vertices), np.asarray(m.triangles))
            self._cache["water"] = mesh
        return self._cache["water"]

    def triangle_s(self) -> tuple[np.ndarray, float]:
        """Where along the centreline each truth triangle's centroid projects, and the
        longest triangle edge (how far a triangle reaches past its centroid's s); once."""
        if "triangle_s" not in self._cache:
            vertices, triangles = self.surface()
            tri = vertices[triangles]
            edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
            s = self.project_to_centreline(tri.mean(1))
            self._cache["triangle_s"] = (s, float(edges.max()) if len(edges) else 0.0)
        return self._cache["triangle_s"]


def load_truth(dataset: Path) -> Truth:
    root = Path(dataset) / DATASET.truth
    if not root.is_dir():
        raise ScoreError(f"{dataset}: no truth/ folder (only a simulated dataset can be scored)")
    try:
        times, poses, _ = read_tum(root / DATASET.trajectory)
        defects = read_json_object(root / DATASET.defects, "the dataset's defects")
        meta = Path(dataset) / DATASET.metadata
        metadata = read_json_object(meta, "metadata.json") if meta.is_file() else {}
        spec = metadata.get("spec") or {}
        centreline = read_centreline(root / DATASET.centreline)
        atlas = read_grid(root / DATASET.atlas_grid, "the atlas pixel mapping")[1]
        laser = read_laser(root / DATASET.laser) if (root / DATASET.laser).is_file() else None
        camera = true_camera(root)
        nominal = Path(dataset) / DATASET.observed / DATASET.camera
        nominal_camera = camera_dict(nominal) if nominal.is_file() else None
    except InputError as exc:
        raise ScoreError(str(exc)) from None
    return Truth(
        root,
        times,
        poses,
        centreline,
        atlas,
        defects.get("defects", []),
        _length(spec.get("tolerance"), meta),
        laser,
        float((spec.get("pipe") or {}).get("ovality", 0.0)),
        camera,
        nominal_camera,
        _image_circle(metadata.get("resolved"), meta),
    )


def _image_circle(resolved: Any, source: Path) -> float:
    """Half the field of view of a fisheye given by `fov` (its image circle); π otherwise
    (params given: the lens's own limit)."""
    camera = ((resolved or {}).get("probe") or {}).get("camera") or {}
    fov = camera.get("fov")
    if camera.get("model") != "OPENCV_FISHEYE" or camera.get("params") is not None or fov is None:
        return math.pi
    try:
        return float(fov) / 2
    except (TypeError, ValueError):
        raise ScoreError(
            f"{source}: resolved.probe.camera.fov: expected an angle in radians, got {fov!r}"
        ) from None


def camera_dict(path: Path) -> dict:
    """A camera.json as {model, width, height, params}, checked to be a COLMAP camera."""
    data = read_json_object(path, "a COLMAP camera {model, width, height, params}")
    camera_from_json(data, str(path))
    return {k: data[k] for k in ("model", "width", "height", "params")}


def true_camera(root: Path) -> dict | None:
    """truth/camera.json; for datasets made before it was written, the camera of the
    truth's COLMAP model; None where neither is there."""
    if (root / DATASET.camera).is_file():
        return camera_dict(root / DATASET.camera)
    if not (root / DATASET.model).is_dir():
        return None
    from pipeline.colmap_model import read_model

    cameras = list(read_model(root / DATASET.model).cameras.values())
    if not cameras:
        return None
    cam = cameras[0]
    return {
        "model": cam.model.name,
        "width": int(cam.width),
        "height": int(cam.height),
        "params": [float(p) for p in cam.params],
    }


def _length(value, source: Path) -> float | None:
    """A length from a dataset's spec ("10 mm" or metres) in metres; None if unset."""
    if value is None:
        return None
    from sim.units import parse_quantity

    try:
        return parse_quantity(value, "length")
    except ValueError as exc:
        raise ScoreError(f"{source}: field 'spec.tolerance': {exc}") from None
