"""The scene model: everything a render needs, with no Mitsuba in it.

`build_scene_model` turns a validated spec into the centreline, the wall atlas and its
maps, the meshes (wall with defects, caps, water), the camera, the lights in the camera
frame and the trajectory. `sim.mitsuba_scene` turns this into a Mitsuba scene; the truth
files of a dataset are written from the same objects, so render and truth cannot differ.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from .atlas import AtlasGrid
from .camera_models import CameraModel, camera_from_spec
from .centreline import Centreline, build_centreline
from .geometry import TriMesh, atlas_grid, build_cap, build_wall, build_water, mesh_edge
from .lighting import led_poses, travel_axes
from .motion import Trajectory, make_trajectory
from .paint import leaves_seed, paint_features
from .seeding import stream_seed
from .spec import Spec
from .wall import WallMaps, make_wall_maps
from .water import make_water_maps, water_grid

log = logging.getLogger(__name__)

MAX_CAP_TEXTURE = 2048


@dataclass
class Surface:
    """A mesh and the material maps over its UV square."""

    name: str
    kind: str  # "wall" | "cap" | "water"
    mesh: TriMesh
    maps: WallMaps | None = None


@dataclass
class SceneModel:
    spec: Spec
    centreline: Centreline
    grid: AtlasGrid
    camera: CameraModel
    trajectory: Trajectory
    surfaces: list[Surface] = field(default_factory=list)
    cam_from_leds: list[np.ndarray] = field(default_factory=list)

    def surface(self, kind: str) -> list[Surface]:
        return [s for s in self.surfaces if s.kind == kind]


def cap_grid(spec: Spec, cl: Centreline, at_end: bool) -> AtlasGrid:
    size = float(cl.size(np.array([cl.length if at_end else 0.0]))[0].max())
    n = int(min(MAX_CAP_TEXTURE, max(16, round(size * spec.wall.atlas_resolution))))
    return AtlasGrid(n / size, 0.0, n, n, size, np.full(n, size), cl.section)


def build_scene_model(spec: Spec) -> SceneModel:
    cl = build_centreline(spec.pipe)
    grid = atlas_grid(spec, cl)
    log.info(
        "wall atlas %d x %d px (%.3g px/mm)", grid.width_px, grid.height_px, grid.px_per_m / 1e3
    )
    maps = make_wall_maps(spec.wall, grid, stream_seed(spec.seed, "wall"))
    paint_seed = stream_seed(spec.seed, "paint")
    paint_features(maps, grid, spec, paint_seed)
    edge = mesh_edge(cl)
    wall = build_wall(spec, cl, grid, maps.displacement, edge)
    log.info("wall mesh: %d vertices, %d faces", len(wall.vertices), len(wall.faces))
    surfaces = [Surface("wall", "wall", wall, maps)]
    for at_end, closed in ((False, spec.pipe.start), (True, spec.pipe.end)):
        if closed == "closed":
            g = cap_grid(spec, cl, at_end)
            cap_maps = make_wall_maps(spec.wall, g, stream_seed(spec.seed, "cap", int(at_end)))
            name = "cap_end" if at_end else "cap_start"
            surfaces.append(Surface(name, "cap", build_cap(spec, cl, at_end), cap_maps))
    water = build_water(spec, cl, edge * 4)
    if water is not None:
        wgrid = water_grid(spec, cl)
        wmaps = make_water_maps(
            spec, cl, wgrid, stream_seed(spec.seed, "water"), leaves_seed(paint_seed)
        )
        surfaces.append(Surface("water", "water", water, wmaps))
    return SceneModel(
        spec=spec,
        centreline=cl,
        grid=grid,
        camera=camera_from_spec(spec.probe.camera),
        trajectory=make_trajectory(spec, cl),
        surfaces=surfaces,
        cam_from_leds=led_poses(spec.probe),
    )


# --------------------------------------------------------------------------- platform


def _cylinder(radius: float, z0: float, z1: float, n: int = 24) -> TriMesh:
    """A closed-side cylinder along local +z (its ends are left open)."""
    phi = np.linspace(0, 2 * math.pi, n, endpoint=False)
    ring = np.stack([radius * np.cos(phi), radius * np.sin(phi)], -1)
    verts = np.concatenate([np.c_[ring, np.full(n, z0)], np.c_[ring, np.full(n, z1)]])
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.concatenate([np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1)])
    return TriMesh(verts, faces)


def _box(lo: np.ndarray, hi: np.ndarray) -> TriMesh:
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    verts = lo + corners * (hi - lo)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return TriMesh(verts, faces)


def platform_mesh(spec: Spec, s_cam: float) -> TriMesh | None:
    """What carries the camera, in the camera frame (pole, rope, crawler or nothing).

    Poles and ropes run from the probe back toward the start of the pipe (where they
    are held); the crawler is a body under the camera. Vertex count never changes, so
    the mesh can be updated every frame without rebuilding the scene.
    """
    p = spec.probe
    if p.platform == "none":
        return None
    axis, _, _ = travel_axes(p.mount)
    if p.platform in ("pole", "rope"):
        radius = p.platform_size if p.platform == "pole" else p.platform_size * 0.4
        mesh = _cylinder(radius, -(s_cam + spec.pipe.max_size()), -p.radius)
        # The cylinder is built along +z; the travel axis maps local z onto it.
        if p.mount == "transverse":
            swap = np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]])
            mesh = TriMesh(mesh.vertices @ swap.T, mesh.faces[:, ::-1])
        return mesh
    # A crawler body under an axial camera (validated in spec), on a mast of 2 half-widths.
    half = p.platform_size
    top = p.radius + 2 * half
    return _box(np.array([-half, top, -3 * half]), np.array([half, top + 1.5 * half, half]))
