"""Reading a dataset's truth/ (and identifying the dataset a run was made from)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class ScoreError(ValueError):
    """Something a user gave `borebench score` that cannot be scored; one line."""


def _json(path: Path, what: str):
    if not path.is_file():
        raise ScoreError(f"{path}: missing (expected {what})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ScoreError(f"{path}: not valid JSON ({exc}); expected {what}") from None


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions (x, y, z, w), shape (N, 3, 3)."""
    x, y, z, w = np.asarray(q, float).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(timestamps, world_from_cam 4 × 4 poses) from a TUM trajectory file."""
    try:
        data = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise ScoreError(f"{path}: not a TUM trajectory ({exc})") from None
    if data.shape[1] != 8:
        raise ScoreError(f"{path}: expected 8 columns 'timestamp tx ty tz qx qy qz qw'")
    poses = np.tile(np.eye(4), (len(data), 1, 1))
    poses[:, :3, :3] = quat_to_matrix(data[:, 4:8] / np.linalg.norm(data[:, 4:8], axis=1)[:, None])
    poses[:, :3, 3] = data[:, 1:4]
    return data[:, 0], poses


@dataclass
class Truth:
    root: Path
    times: np.ndarray
    poses: np.ndarray  # world_from_cam per video frame
    centreline: dict
    atlas_info: dict
    defects: list[dict]
    tolerance_m: float | None = None  # the scene spec's `tolerance`
    _tree: object = field(default=None, repr=False, compare=False)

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
        return self._tree.query(np.atleast_2d(points), workers=-1)[1]

    def nearest_centreline_points(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(self.centreline["points"])[self._nearest_sample(points)]

    def tolerance(self) -> float:
        """τ of the geometry scores: the scene's own, else 1 % of the pipe's size."""
        return self.tolerance_m or 0.01 * float(np.median(self.sizes()))

    def project_to_centreline(self, points: np.ndarray) -> np.ndarray:
        """s of the nearest centreline sample for each point."""
        return np.asarray(self.centreline["s"])[self._nearest_sample(points)]

    def theta_of(self, points: np.ndarray) -> np.ndarray:
        """θ of wall points: from the top, clockwise looking along +s, in [0, 2π)."""
        i = self._nearest_sample(points)
        c = np.asarray(self.centreline["points"])[i]
        t = np.asarray(self.centreline["tangents"])[i]
        up = np.asarray(self.centreline["ups"])[i]
        d = np.atleast_2d(points) - c
        right = np.cross(t, up)
        return np.mod(np.arctan2((d * right).sum(1), (d * up).sum(1)), 2 * math.pi)

    def tangent_at(self, s: np.ndarray) -> np.ndarray:
        tan = np.asarray(self.centreline["tangents"])
        grid = np.asarray(self.centreline["s"])
        out = np.stack([np.interp(s, grid, tan[:, k]) for k in range(3)], -1)
        return out / np.linalg.norm(out, axis=-1, keepdims=True)

    def atlas(self) -> np.ndarray:
        from pipeline.fileio import read_image

        return read_image(self.root / "atlas.png")

    def surface(self) -> tuple[np.ndarray, np.ndarray]:
        import open3d as o3d

        mesh = o3d.io.read_triangle_mesh(str(self.root / "surface.ply"))
        return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def load_truth(dataset: Path) -> Truth:
    root = Path(dataset) / "truth"
    if not root.is_dir():
        raise ScoreError(f"{dataset}: no truth/ folder (only a simulated dataset can be scored)")
    times, poses = read_tum(root / "trajectory.tum")
    defects = _json(root / "defects.json", "the dataset's defects")
    meta = Path(dataset) / "metadata.json"
    spec = json.loads(meta.read_text()).get("spec", {}) if meta.is_file() else {}
    return Truth(
        root,
        times,
        poses,
        _json(root / "centreline.json", "the dataset's centreline"),
        _json(root / "atlas.json", "the atlas pixel mapping"),
        defects.get("defects", []),
        _length(spec.get("tolerance"), meta),
    )


def _length(value, source: Path) -> float | None:
    """A length from a dataset's spec ("10 mm" or metres) in metres; None if unset."""
    if value is None:
        return None
    from sim.units import parse_quantity

    try:
        return parse_quantity(value, "length")
    except ValueError as exc:
        raise ScoreError(f"{source}: field 'spec.tolerance': {exc}") from None
