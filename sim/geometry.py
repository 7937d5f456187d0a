"""Inner-wall meshes along the centreline, with the (s, θ) UV atlas and defects as geometry.

The wall is a structured grid in (s, f): rows at arc lengths s, columns at perimeter
fractions f (see ``sim.atlas``). UV = (f, (s - s_start) / length), so the atlas maps on
with uniform texel density in (s, θ). Rows and columns are refined around defects so
that holes, slots, pits and dents are resolved; holes and slots are cut out of the wall
and get a side wall through the wall thickness. Deposits, dents, pits and leaves displace
the vertices along the wall normal by the displacement map that ``sim.paint`` draws.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .atlas import AtlasGrid, box_normal, box_perimeter, box_point, fraction_of_theta
from .centreline import Centreline
from .spec import Corrosion, Crack, Hole, Slot, Spec


@dataclass
class TriMesh:
    vertices: np.ndarray  # (N, 3) float64, metres
    faces: np.ndarray  # (M, 3) int64, counter-clockwise seen from inside the pipe
    uv: np.ndarray | None = None  # (N, 2) float32
    normals: np.ndarray | None = None  # (N, 3) float32, pointing into the pipe

    def face_areas(self) -> np.ndarray:
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def area(self) -> float:
        return float(self.face_areas().sum())

    def compacted(self) -> TriMesh:
        """Drop vertices no face uses (e.g. inside cut holes)."""
        used = np.unique(self.faces)
        if len(used) == len(self.vertices):
            return self
        remap = np.full(len(self.vertices), -1, np.int64)
        remap[used] = np.arange(len(used))
        uv = None if self.uv is None else self.uv[used]
        normals = None if self.normals is None else self.normals[used]
        return TriMesh(self.vertices[used], remap[self.faces], uv, normals)

    def with_normals(self) -> TriMesh:
        """Area-weighted vertex normals from the faces."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        fn = np.cross(b - a, c - a)
        n = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(n, self.faces[:, k], fn)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
        return TriMesh(self.vertices, self.faces, self.uv, n.astype(np.float32))


def concat_meshes(meshes: list[TriMesh]) -> TriMesh:
    offset, faces = 0, []
    for m in meshes:
        faces.append(m.faces + offset)
        offset += len(m.vertices)
    uv = None
    if all(m.uv is not None for m in meshes):
        uv = np.concatenate([m.uv for m in meshes])
    normals = None
    if all(m.normals is not None for m in meshes):
        normals = np.concatenate([m.normals for m in meshes])
    return TriMesh(np.concatenate([m.vertices for m in meshes]), np.concatenate(faces), uv, normals)


# --------------------------------------------------------------------------- sections


def _unit_box(f: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Points on the box of aspect w/h scaled to a 1 × 1 square; boxes keep their aspect."""
    w, h = np.reshape(sizes, (-1, 2))[0]
    return box_point(f, w, h) / np.array([w, h])


def _oval_axes(oval: tuple[float, float]) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Relative semi-axes (a, b) of an oval section and its major and minor directions."""
    o, angle = oval
    major = np.array([math.sin(angle), math.cos(angle)])
    minor = np.array([math.cos(angle), -math.sin(angle)])  # θ = angle + 90°
    return 1 + o / 2, 1 - o / 2, major, minor


def oval_radius(phi: np.ndarray, oval: tuple[float, float]) -> np.ndarray:
    """Radius of the oval section at polar angle θ = phi, relative to D / 2."""
    a, b, _, _ = _oval_axes(oval)
    psi = phi - oval[1]
    return a * b / np.sqrt((b * np.cos(psi)) ** 2 + (a * np.sin(psi)) ** 2)


def section_xy(
    section: str, f: np.ndarray, sizes: np.ndarray, oval: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """Section-plane points (x right, y up) at perimeter fractions f for sizes (w, h).

    f (...) and sizes (..., 2) broadcast: f[None, :] with sizes[:, None] gives a grid.
    An oval round section keeps θ = 2π f as the polar angle of its points (the atlas'
    columns stay at their θ) and puts them on the ellipse.
    """
    f = np.asarray(f, dtype=np.float64)
    sizes = np.asarray(sizes, dtype=np.float64)
    if section == "round":
        phi = 2 * math.pi * f
        r = 0.5 * sizes[..., :1]
        if oval[0]:
            r = r * oval_radius(phi, oval)[..., None]
        return r * np.stack([np.sin(phi), np.cos(phi)], axis=-1)
    return _unit_box(f, sizes) * sizes


def section_normal_xy(
    section: str, f: np.ndarray, sizes: np.ndarray, oval: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """Outward unit normals in the section plane at perimeter fractions f."""
    f = np.asarray(f, dtype=np.float64)
    if section == "round":
        phi = 2 * math.pi * f
        if oval[0]:  # the gradient of the ellipse's implicit equation
            a, b, major, minor = _oval_axes(oval)
            psi = (phi - oval[1])[..., None]
            n = np.cos(psi) / a**2 * major + np.sin(psi) / b**2 * minor
            return n / np.linalg.norm(n, axis=-1, keepdims=True)
        return np.stack([np.sin(phi), np.cos(phi)], axis=-1)
    w, h = np.reshape(sizes, (-1, 2))[0]
    return box_normal(f, w, h)


def box_corner_fractions(width: float, height: float) -> np.ndarray:
    per = box_perimeter(width, height)
    w2 = width / 2
    return np.array([w2, w2 + height, w2 + height + width, w2 + 2 * height + width]) / per


def section_world(cl: Centreline, s: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """World points c(s) + x·right + y·up; xy is (R, 2) paired with s or (R, C, 2) a grid."""
    pts, tan, ups = cl.frames(s)
    right = np.cross(tan, ups)
    if xy.ndim == 3:
        pts, right, ups = pts[:, None], right[:, None], ups[:, None]
    return pts + xy[..., :1] * right + xy[..., 1:] * ups


def wall_points(spec: Spec, cl: Centreline, s: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Undisplaced wall points at paired (s, f) samples, shape (N, 3)."""
    s = np.atleast_1d(np.asarray(s, dtype=np.float64))
    return section_world(cl, s, section_xy(spec.pipe.section, f, cl.size(s), cl.oval))


def wall_normals(spec: Spec, cl: Centreline, s: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Outward wall normals (into the wall) at paired (s, f) samples, shape (N, 3)."""
    s = np.atleast_1d(np.asarray(s, dtype=np.float64))
    nxy = section_normal_xy(spec.pipe.section, f, cl.size(s), cl.oval)
    _, tan, ups = cl.frames(s)
    return nxy[:, :1] * np.cross(tan, ups) + nxy[:, 1:] * ups


def atlas_grid(spec: Spec, cl: Centreline) -> AtlasGrid:
    """The wall atlas over the whole pipe; rows exactly tile the length (UV v = s / L)."""
    px = spec.wall.atlas_resolution
    height = max(1, int(round(cl.length * px)))
    per = cl.perimeter(np.linspace(0, cl.length, 257)).max()
    width = max(8, int(round(per * px)))
    px_per_m = height / cl.length
    row_s = (np.arange(height) + 0.5) / px_per_m
    return AtlasGrid(px_per_m, 0.0, height, width, float(per), cl.perimeter(row_s), cl.section)


def mesh_edge(cl: Centreline) -> float:
    """Grid spacing of the wall mesh: fine enough for smooth silhouettes and displacements."""
    per = float(cl.perimeter(np.linspace(0, cl.length, 65)).min())
    return float(np.clip(per / 160, 1e-4, 8e-3))


# --------------------------------------------------------------------------- refinement


@dataclass(frozen=True)
class Cut:
    """An outline cut through the wall (hole or slot), in local metres around (s0, f0)."""

    s0: float
    f0: float
    sdf: Callable[[np.ndarray, np.ndarray], np.ndarray]  # signed distance, < 0 inside
    radius: float  # bounding radius


def defect_footprint(defect: object) -> tuple[float, float, float] | None:
    """(half extent along s, half extent around, mesh step) a defect's geometry needs.

    Cracks are paint and bump only (their groove is finer than any sensible mesh).
    """
    if isinstance(defect, Crack):
        return None
    if isinstance(defect, Slot):
        co, si = abs(math.cos(defect.orientation)), abs(math.sin(defect.orientation))
        half_l, half_w = defect.length / 2, defect.width / 2
        return co * half_l + si * half_w, si * half_l + co * half_w, defect.width / 12
    radius = (defect.size if isinstance(defect, Corrosion) else defect.diameter) / 2
    return radius, radius, radius / 12


def defect_fraction(spec: Spec, cl: Centreline, s: float, theta: float) -> float:
    w, h = cl.size(np.array([s]))[0]
    return float(fraction_of_theta(spec.pipe.section, np.array(theta), w, h))


def make_cuts(spec: Spec, cl: Centreline) -> list[Cut]:
    cuts = []
    for d in spec.defects:
        if isinstance(d, Hole):
            r = d.diameter / 2

            def sdf(x, y, r=r):
                return np.hypot(x, y) - r

            cuts.append(Cut(d.s, defect_fraction(spec, cl, d.s, d.theta), sdf, r))
        elif isinstance(d, Slot):
            half, rad = max(0.0, (d.length - d.width) / 2), d.width / 2
            co, si = math.cos(d.orientation), math.sin(d.orientation)

            def sdf(x, y, half=half, rad=rad, co=co, si=si):
                along, across = x * co + y * si, -x * si + y * co
                return np.hypot(np.maximum(np.abs(along) - half, 0.0), across) - rad

            cuts.append(Cut(d.s, defect_fraction(spec, cl, d.s, d.theta), sdf, d.length / 2))
    return cuts


def _refine(base: np.ndarray, bands: list[tuple[float, float, float]], lo: float, hi: float):
    """Replace base samples inside each (centre, half-width, step) band by uniform fine ones."""
    keep = np.ones(len(base), bool)
    fine = []
    for centre, half, step in bands:
        a, b = max(lo, centre - half), min(hi, centre + half)
        if b > a:
            keep &= ~((base > a) & (base < b))
            fine.append(np.linspace(a, b, int(math.ceil((b - a) / step)) + 1))
    merged = np.unique(np.concatenate([base[keep], *fine]))
    # Near-coincident samples from overlapping bands would make sliver rows.
    gaps = np.diff(merged) > 1e-9 * max(1.0, hi - lo)
    return merged[np.concatenate([[True], gaps])]


def wall_samples(spec: Spec, cl: Centreline, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Row s values and column fractions of the wall grid, refined around defects."""
    length = cl.length
    n_rows = max(2, int(math.ceil(length / edge)) + 1)
    rows = np.unique(np.concatenate([np.linspace(0, length, n_rows), cl.breakpoints()]))
    per = float(cl.perimeter(np.array([0.0]))[0])
    n_cols = max(24, int(math.ceil(per / edge)))
    cols = np.linspace(0.0, 1.0, n_cols + 1)
    row_bands, col_bands = [], []
    for d in spec.defects:
        footprint = defect_footprint(d)
        if footprint is None:
            continue
        half_s, half_a, step = footprint
        # Finer than the base grid, but never below 10 µm.
        step = min(max(step, 1e-5), edge)
        row_bands.append((d.s, 1.6 * half_s, step))
        f0 = defect_fraction(spec, cl, d.s, d.theta)
        p = float(cl.perimeter(np.array([d.s]))[0])
        for shift in (-1.0, 0.0, 1.0):  # bands that cross the seam
            col_bands.append((f0 + shift, 1.6 * half_a / p, step / p))
    rows = _refine(rows, row_bands, 0.0, length)
    cols = _refine(cols, col_bands, 0.0, 1.0)
    if spec.pipe.section == "box":
        w, h = spec.pipe.width, spec.pipe.height
        corners = box_corner_fractions(w, h)
        cols = cols[np.min(np.abs(cols[:, None] - corners[None]), axis=1) > 1e-9]
        # Doubled corner columns: each side gets its own normals, so corners stay sharp.
        cols = np.sort(np.concatenate([cols, corners, corners]))
    return rows, cols


# --------------------------------------------------------------------------- wall


def sample_map(grid: AtlasGrid, image: np.ndarray, s: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Bilinear lookup of an atlas-space map at (s rows, f columns); wraps around the wall."""
    y = (np.asarray(s) - grid.s_start) * grid.px_per_m - 0.5
    x = np.asarray(f) * grid.width_px - 0.5
    y0 = np.clip(np.floor(y).astype(np.int64), 0, grid.height_px - 1)
    y1 = np.clip(y0 + 1, 0, grid.height_px - 1)
    wy = np.clip(y - y0, 0.0, 1.0)[:, None]
    x0 = np.floor(x).astype(np.int64)
    wx = (x - x0)[None, :]
    x0m, x1m = np.mod(x0, grid.width_px), np.mod(x0 + 1, grid.width_px)
    top = image[y0][:, x0m] * (1 - wx) + image[y0][:, x1m] * wx
    bottom = image[y1][:, x0m] * (1 - wx) + image[y1][:, x1m] * wx
    return top * (1 - wy) + bottom * wy


def _grid_faces(n_rows: int, n_cols: int) -> np.ndarray:
    """Two triangles per grid cell, wound so that the normal points into the pipe."""
    r, c = np.meshgrid(np.arange(n_rows - 1), np.arange(n_cols - 1), indexing="ij")
    v00 = (r * n_cols + c).ravel()
    v01, v10, v11 = v00 + 1, v00 + n_cols, v00 + n_cols + 1
    return np.concatenate([np.stack([v00, v11, v01], 1), np.stack([v00, v10, v11], 1)])


def build_wall(
    spec: Spec,
    cl: Centreline,
    grid: AtlasGrid,
    displacement: np.ndarray | None,
    edge: float,
) -> TriMesh:
    """The inner wall: displaced grid, with holes and slots cut and their side walls added."""
    rows, cols = wall_samples(spec, cl, edge)
    sizes = cl.size(rows)
    xy = section_xy(spec.pipe.section, cols[None, :], sizes[:, None], cl.oval)
    if displacement is not None:
        disp = sample_map(grid, displacement, rows, cols)
        nxy = _displacement_directions(spec, cols, cl.oval)
        xy = xy - disp[..., None] * nxy[None]
    verts = section_world(cl, rows, xy).reshape(-1, 3)
    uv = np.stack(np.meshgrid(cols, rows / cl.length, indexing="xy"), -1).reshape(-1, 2)
    faces = _grid_faces(len(rows), len(cols))
    faces = faces[_nondegenerate(verts, faces)]
    mesh = TriMesh(verts, faces, uv.astype(np.float32))
    cuts = make_cuts(spec, cl)
    if cuts:
        s_v, f_v = np.repeat(rows, len(cols)), np.tile(cols, len(rows))
        mesh = _cut_holes(spec, cl, mesh, s_v, f_v, cuts)
    mesh = _seam_normals(mesh.with_normals(), len(rows), len(cols)).compacted()
    walls = [_cut_side_wall(spec, cl, c) for c in cuts]
    return concat_meshes([mesh, *walls])


def _displacement_directions(
    spec: Spec, cols: np.ndarray, oval: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """Section-plane directions vertices move along; both copies of a box corner share one."""
    if spec.pipe.section == "round":
        return section_normal_xy("round", cols, None, oval)
    w, h = spec.pipe.width, spec.pipe.height
    nxy = section_normal_xy("box", cols, np.array([w, h]))
    at_corner = np.min(np.abs(cols[:, None] - box_corner_fractions(w, h)[None]), axis=1) < 1e-9
    diag = np.sign(box_point(cols, w, h))  # (±1, ±1) at the corners
    diag /= np.linalg.norm(diag, axis=-1, keepdims=True)
    return np.where(at_corner[:, None], diag, nxy)


def _nondegenerate(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = (verts[faces[:, k]] for k in range(3))
    return np.linalg.norm(np.cross(b - a, c - a), axis=1) > 1e-18


def _seam_normals(mesh: TriMesh, n_rows: int, n_cols: int) -> TriMesh:
    """Average the normals of the duplicated first/last columns so the seam is invisible."""
    grid = mesh.normals[: n_rows * n_cols].reshape(n_rows, n_cols, 3)
    avg = grid[:, 0] + grid[:, -1]
    avg /= np.maximum(np.linalg.norm(avg, axis=1, keepdims=True), 1e-30)
    grid[:, 0] = grid[:, -1] = avg
    return mesh


def _local_offsets(cl: Centreline, cut: Cut, s: np.ndarray, f: np.ndarray) -> tuple:
    """(along s, around) metres from a cut's centre, around wrapped to the nearer side."""
    df = np.mod(f - cut.f0 + 0.5, 1.0) - 0.5
    return s - cut.s0, df * cl.perimeter(np.atleast_1d(s))


def _cut_holes(spec: Spec, cl: Centreline, mesh: TriMesh, s_v, f_v, cuts: list[Cut]) -> TriMesh:
    """Drop faces inside the outlines and move the vertices around them onto the outlines."""
    faces = mesh.faces
    s_c = s_v[faces].mean(axis=1)
    # A face's corners can straddle the seam (f = 0 and 1): average on the circle.
    f_c = np.mod(np.angle(np.exp(2j * math.pi * f_v[faces]).mean(axis=1)) / (2 * math.pi), 1.0)
    removed = np.zeros(len(faces), bool)
    for cut in cuts:
        near = np.flatnonzero(np.abs(s_c - cut.s0) < 2 * cut.radius)
        x, y = _local_offsets(cl, cut, s_c[near], f_c[near])
        removed[near[cut.sdf(x, y) < 0]] = True
    if not removed.any():
        return mesh
    kept = faces[~removed]
    boundary = np.intersect1d(np.unique(kept), np.unique(faces[removed]))
    verts, uv = mesh.vertices.copy(), mesh.uv.copy()
    for cut in cuts:
        x, y = _local_offsets(cl, cut, s_v[boundary], f_v[boundary])
        mine = np.hypot(x, y) < 2 * cut.radius
        idx = boundary[mine]
        ang = np.arctan2(y[mine], x[mine])
        rad = _boundary_radius(cut, ang)
        s_new = cut.s0 + rad * np.cos(ang)
        f_new = cut.f0 + rad * np.sin(ang) / cl.perimeter(s_new)
        # Seam copies (f = 0 and f = 1) stay on their own side of the seam.
        f_new = f_new - np.round(f_new - f_v[idx])
        verts[idx] = wall_points(spec, cl, s_new, f_new)
        uv[idx] = np.stack([f_new, s_new / cl.length], -1)
    return TriMesh(verts, kept, uv)


def _boundary_radius(cut: Cut, ang: np.ndarray) -> np.ndarray:
    """Distance from the cut centre to its outline along directions `ang` (bisection)."""
    lo, hi = np.zeros_like(ang), np.full_like(ang, 2 * cut.radius)
    dx, dy = np.cos(ang), np.sin(ang)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        inside = cut.sdf(mid * dx, mid * dy) < 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return 0.5 * (lo + hi)


def _cut_side_wall(spec: Spec, cl: Centreline, cut: Cut) -> TriMesh:
    """The bore of a hole or slot: a band from the inner wall outward through the thickness."""
    n = 96
    ang = np.linspace(0, 2 * math.pi, n + 1)
    rad = _boundary_radius(cut, ang)
    s = cut.s0 + rad * np.cos(ang)
    f = cut.f0 + rad * np.sin(ang) / cl.perimeter(s)
    inner = wall_points(spec, cl, s, f)
    outer = inner + spec.pipe.wall_thickness * wall_normals(spec, cl, s, f)
    i = np.arange(n)
    faces = np.concatenate(
        [np.stack([i, i + 1, i + n + 1], 1), np.stack([i + 1, i + n + 2, i + n + 1], 1)]
    )
    uv = np.tile(np.stack([np.mod(f, 1.0), s / cl.length], -1), (2, 1))
    return TriMesh(np.concatenate([inner, outer]), faces, uv.astype(np.float32)).with_normals()


# --------------------------------------------------------------------------- caps, water


def build_cap(spec: Spec, cl: Centreline, at_end: bool, rings: int = 16) -> TriMesh:
    """A flat floor or cap closing the pipe at its start or end, planar UVs in [0, 1]²."""
    s = np.array([cl.length if at_end else 0.0])
    size = cl.size(s)
    _, cols = wall_samples(spec, cl, edge=float(cl.perimeter(s)[0]) / 256)
    f = np.unique(cols[cols < 1.0])  # the wall's own columns: no gap at the rim
    rim = section_xy(spec.pipe.section, f, size, cl.oval)  # (C, 2)
    scale = np.linspace(1.0, 0.0, rings + 1)[:-1]
    xy = np.concatenate([(scale[:, None, None] * rim[None]).reshape(-1, 2), np.zeros((1, 2))])
    verts = section_world(cl, np.full(len(xy), s[0]), xy)
    n = len(f)
    a = np.arange(n)
    b = (a + 1) % n
    faces = [
        tri
        for r in range(rings - 1)
        for tri in (
            np.stack([r * n + a, r * n + b, (r + 1) * n + b], 1),
            np.stack([r * n + a, (r + 1) * n + b, (r + 1) * n + a], 1),
        )
    ]
    last = (rings - 1) * n
    faces.append(np.stack([last + a, last + b, np.full(n, rings * n)], 1))
    faces = np.concatenate(faces)
    if at_end:  # the start cap faces +s, the end cap faces -s: both into the pipe
        faces = faces[:, ::-1]
    uv = (xy / max(size[0]) + 0.5).astype(np.float32)
    return TriMesh(verts, faces, uv).with_normals()


def build_water(spec: Spec, cl: Centreline, edge: float) -> TriMesh | None:
    """A flat water surface across the section bottom over the water's s range."""
    if spec.water is None:
        return None
    w = spec.water
    s_end = cl.length if w.s_end is None else min(w.s_end, cl.length)
    n = max(2, int(math.ceil((s_end - w.s_start) / edge)) + 1)
    s = np.linspace(w.s_start, s_end, n)
    size = cl.size(s)
    y = -size[:, 1] / 2 + w.depth
    if spec.pipe.section == "round":
        half = np.sqrt(np.maximum((size[:, 0] / 2) ** 2 - y**2, 0.0))
    else:
        half = size[:, 0] / 2
    xy = np.stack([np.stack([-half, y], -1), np.stack([half, y], -1)], axis=1)  # (n, 2, 2)
    verts = section_world(cl, s, xy).reshape(-1, 3)
    faces = _grid_faces(n, 2)[:, ::-1]  # facing up, toward the section top
    # The water's maps (sim.water) span its own s range, from one water line to the other.
    v = (s - w.s_start) / max(s_end - w.s_start, 1e-12)
    uv = np.stack(np.meshgrid([0.0, 1.0], v, indexing="xy"), -1).reshape(-1, 2)
    return TriMesh(verts, faces, uv.astype(np.float32)).with_normals()


# --------------------------------------------------------------------------- areas


def analytic_wall_area(cl: Centreline) -> float:
    """Exact inner-wall area of the undisturbed pipe (Pappus for bends, frustums)."""
    total = 0.0
    for p in cl.pieces:
        (w0, h0), (w1, h1) = p.size0, p.size1
        if cl.section == "round":
            total += math.pi * (w0 + w1) / 2 * math.hypot(p.length, (w1 - w0) / 2)
        else:
            top = (w0 + w1) / 2 * math.hypot(p.length, (h1 - h0) / 2)
            side = (h0 + h1) / 2 * math.hypot(p.length, (w1 - w0) / 2)
            total += 2 * (top + side)
    return total


def analytic_cap_area(spec: Spec, cl: Centreline, at_end: bool) -> float:
    w, h = cl.size(np.array([cl.length if at_end else 0.0]))[0]
    return math.pi * w * w / 4 if spec.pipe.section == "round" else w * h
