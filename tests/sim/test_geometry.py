"""Wall meshes: analytic areas to 0.1 %, UV ↔ (s, θ) consistency, defects as geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.atlas import box_fraction_of_point, box_point, fraction_of_theta
from sim.centreline import build_centreline
from sim.geometry import (
    analytic_cap_area,
    analytic_wall_area,
    atlas_grid,
    build_cap,
    build_wall,
    mesh_edge,
    section_normal_xy,
    section_xy,
    wall_points,
)
from sim.spec import parse_spec

PIPES = {
    "straight": {
        "section": "round",
        "diameter": "15 mm",
        "segments": [{"type": "straight", "length": "200 mm"}],
    },
    "bends": {
        "section": "round",
        "diameter": "20 mm",
        "segments": [
            {"type": "straight", "length": "50 mm"},
            {"type": "bend", "radius": "60 mm", "angle": "90 deg", "toward": "left"},
            {"type": "bend", "radius": "40 mm", "angle": "45 deg", "toward": "down"},
            {"type": "straight", "length": "30 mm"},
        ],
    },
    "reducer": {
        "section": "round",
        "diameter": "300 mm",
        "segments": [
            {"type": "straight", "length": "500 mm"},
            {"type": "reducer", "length": "200 mm", "diameter": "200 mm"},
            {"type": "straight", "length": "300 mm"},
        ],
    },
    "box_bend": {
        "section": "box",
        "width": "20 mm",
        "height": "20 mm",
        "segments": [
            {"type": "straight", "length": "100 mm"},
            {"type": "bend", "radius": "50 mm", "angle": "60 deg", "toward": "right"},
        ],
    },
    "box_reducer": {
        "section": "box",
        "width": "300 mm",
        "height": "200 mm",
        "segments": [
            {"type": "reducer", "length": "400 mm", "width": "150 mm", "height": "100 mm"}
        ],
    },
    "shaft": {
        "section": "round",
        "diameter": "1 m",
        "inclination": "-90 deg",
        "end": "closed",
        "segments": [{"type": "straight", "length": "3 m"}],
    },
}


def spec_with(tiny_dict: dict, pipe: dict, defects: list | None = None):
    d = tiny_dict
    d["pipe"] = pipe
    d["defects"] = defects or []
    d["motion"] = {"length": "5 mm", "speed": "10 mm/s"}
    d["probe"]["radius"] = "1 mm"
    return parse_spec(d)


@pytest.mark.parametrize("name", list(PIPES))
def test_wall_area_matches_analytic(tiny_dict, name):
    spec = spec_with(tiny_dict, PIPES[name])
    cl = build_centreline(spec.pipe)
    mesh = build_wall(spec, cl, atlas_grid(spec, cl), None, mesh_edge(cl))
    assert mesh.area() == pytest.approx(analytic_wall_area(cl), rel=1e-3)


@pytest.mark.parametrize("name", ["straight", "box_bend", "shaft"])
def test_cap_area_matches_analytic(tiny_dict, name):
    spec = spec_with(tiny_dict, PIPES[name])
    cl = build_centreline(spec.pipe)
    cap = build_cap(spec, cl, at_end=True)
    assert cap.area() == pytest.approx(analytic_cap_area(spec, cl, True), rel=1e-3)
    # It faces back into the pipe (against the tangent at the end).
    _, tan, _ = cl.frames(np.array([cl.length]))
    assert (cap.normals @ tan[0] < 0).all()


@pytest.mark.parametrize("name", ["bends", "box_bend", "reducer"])
def test_uv_maps_to_s_theta(tiny_dict, name):
    """Each vertex sits where its UV says: s = v · length, fraction f = u."""
    spec = spec_with(tiny_dict, PIPES[name])
    cl = build_centreline(spec.pipe)
    mesh = build_wall(spec, cl, atlas_grid(spec, cl), None, mesh_edge(cl))
    s = mesh.uv[:, 1].astype(np.float64) * cl.length
    f = mesh.uv[:, 0].astype(np.float64)
    # float32 UVs limit this to ~1e-7 of the length
    err = np.linalg.norm(wall_points(spec, cl, s, f) - mesh.vertices, axis=1)
    assert err.max() < 2e-7 * cl.length + 1e-7


def test_theta_convention_top_and_clockwise(tiny_dict):
    """θ = 0 is the top; θ = 90° is on the right looking along +s (pipe along +X: -Y)."""
    spec = spec_with(tiny_dict, PIPES["straight"])
    cl = build_centreline(spec.pipe)
    top, right = wall_points(spec, cl, np.array([0.1, 0.1]), np.array([0.0, 0.25]))
    assert top[2] == pytest.approx(0.0075) and right[1] == pytest.approx(-0.0075)


def test_box_perimeter_round_trip():
    f = np.linspace(0, 1, 101)[:-1]
    xy = box_point(f, 0.3, 0.2)
    assert np.allclose(box_fraction_of_point(xy[:, 0], xy[:, 1], 0.3, 0.2), f)
    assert fraction_of_theta("box", math.radians(90), 0.2, 0.2) == pytest.approx(0.25)


def test_hole_is_cut_through_the_wall(tiny_dict):
    defects = [{"type": "hole", "s": "100 mm", "theta": "90 deg", "diameter": "4 mm"}]
    spec = spec_with(tiny_dict, PIPES["straight"], defects)
    cl = build_centreline(spec.pipe)
    mesh = build_wall(spec, cl, atlas_grid(spec, cl), None, mesh_edge(cl))
    r, t = 0.002, spec.pipe.wall_thickness
    expected = analytic_wall_area(cl) - math.pi * r * r + 2 * math.pi * r * t
    assert mesh.area() == pytest.approx(expected, rel=2e-4)
    # No face of the inner wall covers the hole's centre: a ray from the axis escapes.
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
    rays = np.array([[0.1, 0, 0, 0, -1, 0], [0.1, 0, 0, 0, 1, 0]], np.float32)  # -Y = θ 90°
    hits = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    assert np.isinf(hits[0]) and hits[1] == pytest.approx(0.0075, rel=1e-3)


def test_dent_displaces_the_wall_inward(tiny_dict):
    spec = spec_with(tiny_dict, PIPES["straight"])
    cl = build_centreline(spec.pipe)
    grid = atlas_grid(spec, cl)
    disp = np.zeros((grid.height_px, grid.width_px), np.float32)
    row = int(0.1 * grid.px_per_m)
    disp[row - 20 : row + 20, :] = 0.001  # a 1 mm ring pushed in
    mesh = build_wall(spec, cl, grid, disp, mesh_edge(cl))
    near = np.abs(mesh.vertices[:, 0] - 0.1) < 0.5 * 20 / grid.px_per_m
    radius = np.hypot(mesh.vertices[near, 1], mesh.vertices[near, 2])
    assert radius == pytest.approx(np.full(near.sum(), 0.0065), abs=1e-6)


def test_ovality_shapes_the_wall_as_specified():
    import tomllib

    from sim.spec import SCENES_DIR

    data = tomllib.loads((SCENES_DIR / "tiny.toml").read_text())
    data["defects"] = []
    data["pipe"].update(ovality=0.04, ovality_angle="30 deg")
    spec = parse_spec(data)
    cl = build_centreline(spec.pipe)
    rows, cols = np.array([0.05]), np.linspace(0, 1, 721)[:-1]
    xy = section_xy("round", cols, cl.size(rows), cl.oval)
    radius = np.hypot(xy[:, 0], xy[:, 1])
    d = spec.pipe.diameter
    # (Dmax - Dmin) / D as specified, Dmax along θ = 30°, the mean diameter kept.
    dmax, dmin = 2 * radius.max(), 2 * radius.min()
    assert abs((dmax - dmin) / d - 0.04) < 1e-6 and abs((dmax + dmin) / 2 - d) < 1e-9
    assert abs(cols[np.argmax(radius)] * 360 % 180 - 30) < 0.6
    # The mesh follows (away from the dent-free wall's relief) and its normals are the
    # ellipse's: square to the wall's tangent around the section.
    mesh = build_wall(spec, cl, atlas_grid(spec, cl), None, mesh_edge(cl))
    pts, tan, ups = cl.frames(np.array([0.05]))
    v = mesh.vertices - pts[0]
    v -= np.outer(v @ tan[0], tan[0])
    r_mesh = np.linalg.norm(v, axis=1)
    assert abs(2 * r_mesh.max() - dmax) < 1e-6 and abs(2 * r_mesh.min() - dmin) < 1e-6
    n = section_normal_xy("round", cols, None, cl.oval)
    t = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    assert np.abs((n * t).sum(-1)).max() < 1e-6
