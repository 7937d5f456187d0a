"""PLY meshes and point clouds: our binary writer (truth surfaces), Open3D geometry
written atomically, and a checked reader for anything another tool gives."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .files import atomic_path


def write_mesh_ply(
    path: Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray | None = None,
    uv: np.ndarray | None = None,
) -> None:
    """Binary little-endian PLY: double x y z, optional float normals and u v, int faces."""
    n = len(vertices)
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if uv is not None:
        fields += [("u", "<f4"), ("v", "<f4")]
    vert = np.empty(n, dtype=fields)
    vert["x"], vert["y"], vert["z"] = np.asarray(vertices).T
    if normals is not None:
        vert["nx"], vert["ny"], vert["nz"] = np.asarray(normals).T
    if uv is not None:
        vert["u"], vert["v"] = np.asarray(uv).T
    face = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"], face["i"] = 3, faces
    types = {"<f8": "double", "<f4": "float"}
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property {types[t]} {name}" for name, t in fields]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        f.write(vert.tobytes())
        f.write(face.tobytes())


def write_open3d(path: Path, geometry: Any) -> None:
    """An Open3D TriangleMesh or PointCloud as PLY, atomically."""
    import open3d as o3d

    with atomic_path(path, keep_name=True) as tmp:
        if isinstance(geometry, o3d.geometry.TriangleMesh):
            ok = o3d.io.write_triangle_mesh(str(tmp), geometry)
        else:
            ok = o3d.io.write_point_cloud(str(tmp), geometry)
        if not ok:
            raise OSError(f"{path}: Open3D could not write it")


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices and triangles (None for a point cloud) of a PLY file."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: missing (expected a PLY point cloud or mesh)")
    with path.open("rb") as f:
        magic = f.read(3)
    if magic != b"ply":
        raise InputError(f"{path}: not a PLY file (expected a PLY point cloud or mesh)")
    mesh = o3d.io.read_triangle_mesh(str(path))
    if len(mesh.triangles) and len(mesh.vertices):
        vertices, triangles = np.asarray(mesh.vertices, float), np.asarray(mesh.triangles)
    else:
        vertices, triangles = np.asarray(o3d.io.read_point_cloud(str(path)).points, float), None
    if not len(vertices):
        raise InputError(f"{path}: unreadable or empty PLY (expected vertices, maybe faces)")
    if not np.all(np.isfinite(vertices)):
        raise InputError(f"{path}: PLY vertices hold non-finite coordinates")
    return vertices, triangles
