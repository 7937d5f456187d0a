"""Scene features painted onto the wall maps: defects, deposits and fallen leaves.

Each feature is placed in physical wall coordinates (s, arc position) and painted only in
its bounding box of texels (wrapping around the seam), so cost follows the feature's size,
not the atlas's. Sizes are physical; edges are anti-aliased over about one texel. Holes and
slots only paint darkness: the geometry is cut elsewhere. Water is geometry, not paint.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from .atlas import AtlasGrid, box_point, fraction_of_theta
from .colour import rgb8, smoothstep
from .noise import Patch
from .seeding import generator, sub_seed
from .spec import (
    Bend,
    Corrosion,
    Crack,
    Dent,
    Deposit,
    Hole,
    Leaves,
    Pipe,
    Pit,
    Reducer,
    Slot,
    Spec,
)
from .wall import WallMaps

log = logging.getLogger(__name__)

Array = np.ndarray
_BLOCK_TEXELS = 1 << 20


# --------------------------------------------------------------------------- placement


def section_size_at(pipe: Pipe, s: float) -> tuple[float, float]:
    """(width, height) of the section at s (reducers change it linearly; round: w = h = d)."""
    size = (pipe.diameter, pipe.diameter) if pipe.section == "round" else (pipe.width, pipe.height)
    pos = 0.0
    for seg in pipe.segments:
        length = seg.radius * seg.angle if isinstance(seg, Bend) else seg.length
        if isinstance(seg, Reducer):
            end = (
                (seg.diameter, seg.diameter) if pipe.section == "round" else (seg.width, seg.height)
            )
            if s <= pos + length:
                t = min(max((s - pos) / length, 0.0), 1.0)
                return (size[0] + (end[0] - size[0]) * t, size[1] + (end[1] - size[1]) * t)
            size = end
        elif s <= pos + length:
            return size
        pos += length
    return size


def perimeter_fraction(pipe: Pipe, s: float, theta: float) -> float:
    """Perimeter fraction of angle θ at s (θ / 2π for round sections)."""
    w, h = section_size_at(pipe, s)
    return float(fraction_of_theta(pipe.section, np.asarray(theta), w, h))


def grid_texel(grid: AtlasGrid) -> float:
    """The coarser texel size of the grid (m)."""
    return max(1.0 / grid.px_per_m, grid.perimeter_m / grid.width_px)


def _local(p: Patch, s0: float, f0: float, angle: float) -> tuple[Array, Array]:
    """Texel coordinates (m) in a frame at (s0, f0) turned by ``angle`` from +s toward +θ."""
    du, dv = p.offsets(s0, f0)
    ca, sa = np.float32(math.cos(angle)), np.float32(math.sin(angle))
    return du * ca + dv * sa, -du * sa + dv * ca


def _blend(albedo: Array, colour: Array, alpha: Array) -> Array:
    """Channel-last colours (h, w, 3) blended toward ``colour`` by ``alpha`` (h, w)."""
    return albedo + (np.asarray(colour, np.float32) - albedo) * alpha[..., None]


class _Edit:
    """The maps of one patch, read on entry and written back by :meth:`commit`."""

    def __init__(self, maps: WallMaps, p: Patch) -> None:
        self.maps, self.p = maps, p
        self.albedo = p.get(maps.albedo).astype(np.float32)
        self.roughness = p.get(maps.roughness).astype(np.float32)
        self.metallic = p.get(maps.metallic).astype(np.float32)
        self.height = p.get(maps.height).astype(np.float32)
        self.displacement = p.get(maps.displacement).astype(np.float32)

    def coat(self, alpha: Array, colour: Array, roughness: float | Array, metallic: float) -> None:
        self.albedo = _blend(self.albedo, colour, alpha)
        self.roughness += (roughness - self.roughness) * alpha
        self.metallic += (np.float32(metallic) - self.metallic) * alpha

    def commit(self) -> None:
        m, p = self.maps, self.p
        p.put(m.albedo, np.clip(self.albedo, 0.0, 1.0))
        p.put(m.roughness, np.clip(self.roughness, 0.0, 1.0))
        p.put(m.metallic, np.clip(self.metallic, 0.0, 1.0))
        p.put(m.height, self.height)
        p.put(m.displacement, self.displacement)


def _disc_alpha(r: Array, radius: float, texel: float) -> Array:
    """Coverage of a disc edge: 1 inside, 0 beyond half a texel outside the outline."""
    return np.clip((radius - r) / texel + 0.5, 0.0, 1.0).astype(np.float32)


# --------------------------------------------------------------------------- defects


def _hole(maps: WallMaps, grid: AtlasGrid, spec: Spec, d: Hole, seed: int) -> None:
    radius = d.diameter / 2
    _opening(maps, grid, spec, d, radius, radius, lambda u, v: np.hypot(u, v) - radius)


def _slot(maps: WallMaps, grid: AtlasGrid, spec: Spec, d: Slot, seed: int) -> None:
    half_len = max(d.length - d.width, 0.0) / 2
    half = d.length / 2

    def dist(u: Array, v: Array) -> Array:  # signed distance to the stadium outline
        return np.hypot(np.maximum(np.abs(u) - half_len, 0.0), v) - d.width / 2

    _opening(maps, grid, spec, d, half, half, dist, d.orientation)


def _opening(
    maps: WallMaps,
    grid: AtlasGrid,
    spec: Spec,
    d: Hole | Slot,
    half_s: float,
    half_a: float,
    dist: Callable[[Array, Array], Array],
    angle: float = 0.0,
) -> None:
    """A hole through the wall: its coverage of each texel (`WallMaps.opening`), which the
    truth atlas shows black; the rendered wall keeps its material up to the outline,
    where the mesh is cut, and on the opening's bore."""
    f0 = perimeter_fraction(spec.pipe, d.s, d.theta)
    p = Patch.around(grid, d.s, f0, half_s + 2 * grid_texel(grid), half_a + 2 * grid_texel(grid))
    if p is None:
        return
    u, v = _local(p, d.s, f0, angle)
    alpha = np.clip(-dist(u, v) / p.texel + 0.5, 0.0, 1.0).astype(np.float32)
    if maps.opening is None:
        maps.opening = np.zeros(maps.metallic.shape, np.float32)
    p.put(maps.opening, np.maximum(p.get(maps.opening), alpha))


def _pit(maps: WallMaps, grid: AtlasGrid, spec: Spec, d: Pit, seed: int) -> None:
    radius = d.diameter / 2
    f0 = perimeter_fraction(spec.pipe, d.s, d.theta)
    p = Patch.around(grid, d.s, f0, radius * 1.6, radius * 1.6)
    if p is None:
        return
    u, v = _local(p, d.s, f0, 0.0)
    r = np.hypot(u, v)
    inside = np.clip(1.0 - (r / radius) ** 2, 0.0, 1.0)
    alpha = _disc_alpha(r, radius, p.texel)
    halo = smoothstep(radius * 1.5, radius, r) * 0.25  # corrosion products around the pit
    e = _Edit(maps, p)
    e.albedo *= (1.0 - alpha * (0.45 + 0.45 * inside) - halo * (1.0 - alpha))[..., None]
    e.coat(halo, rgb8(110, 64, 36), 0.9, 0.0)
    e.roughness += (0.9 - e.roughness) * alpha
    e.metallic *= 1.0 - alpha
    e.displacement -= (d.depth * inside).astype(np.float32)
    e.commit()


def _dent(maps: WallMaps, grid: AtlasGrid, spec: Spec, d: Dent, seed: int) -> None:
    radius = d.diameter / 2
    f0 = perimeter_fraction(spec.pipe, d.s, d.theta)
    p = Patch.around(grid, d.s, f0, radius, radius)
    if p is None:
        return
    u, v = _local(p, d.s, f0, 0.0)
    r = np.hypot(u, v)
    bump = np.where(r < radius, np.cos(np.pi * np.minimum(r / radius, 1.0) / 2) ** 2, 0.0)
    e = _Edit(maps, p)
    e.displacement += (d.depth * bump).astype(np.float32)
    # A faint scuff where whatever dented the wall rubbed it.
    scuff = smoothstep(0.6, 1.4, p.fbm(sub_seed(seed, "scuff"), radius * 0.6) + 1.2 * bump)
    scuff *= smoothstep(0.9 * radius, 0.5 * radius, r)
    e.albedo *= (1.0 - 0.08 * scuff)[..., None]
    e.roughness += (0.1 * scuff).astype(np.float32)
    e.commit()


def _corrosion(maps: WallMaps, grid: AtlasGrid, spec: Spec, d: Corrosion, seed: int) -> None:
    radius = d.size / 2
    f0 = perimeter_fraction(spec.pipe, d.s, d.theta)
    p = Patch.around(grid, d.s, f0, radius * 1.55, radius * 1.55)
    if p is None:
        return
    u, v = _local(p, d.s, f0, 0.0)
    # Ragged toward the edge, solid in the middle.
    ragged = np.clip(p.fbm(sub_seed(seed, "edge"), radius * 0.8), -1.0, 1.0)
    rho = np.hypot(u, v) / radius * (1.0 + 0.3 * ragged)
    alpha = smoothstep(1.05, 0.7, rho)
    tone = p.fbm(sub_seed(seed, "tone"), radius * 0.4, finest=0.0003)
    rust = _blend(
        np.broadcast_to(rgb8(150, 74, 34), alpha.shape + (3,)),
        rgb8(78, 40, 24),
        smoothstep(-1.2, 1.2, tone),
    )
    e = _Edit(maps, p)
    e.coat(alpha, rust, 0.9, 0.0)
    # Material loss: noisy, scaled so its mean inside the patch is the stated depth.
    loss = alpha * np.maximum(1.0 + 0.6 * p.fbm(sub_seed(seed, "loss"), radius * 0.3), 0.0)
    core = alpha > 0.5
    if np.any(core):
        loss *= d.depth / max(float(loss[core].mean()), 1e-12)
    e.displacement -= loss.astype(np.float32)
    e.height += (0.00008 * alpha * tone).astype(np.float32)
    e.commit()


def _crack(maps: WallMaps, grid: AtlasGrid, spec: Spec, d: Crack, seed: int) -> None:
    rng = generator(seed)
    f0 = perimeter_fraction(spec.pipe, d.s, d.theta)
    main = _crack_path(rng, d.length, d.orientation)
    paths = [(main, d.width)]
    # A few short branches leave the main crack at random points.
    for _ in range(int(rng.integers(0, 3))):
        start = main[int(rng.integers(len(main) // 5, 4 * len(main) // 5))]
        angle = d.orientation + rng.choice([-1, 1]) * rng.uniform(0.5, 1.1)
        branch = _crack_path(rng, d.length * rng.uniform(0.1, 0.3), angle)
        paths.append((branch - branch[0] + start, d.width * 0.5))
    pts = np.concatenate([q for q, _ in paths])
    margin = 3 * d.width + 2 * grid_texel(grid)
    half_s = float(np.abs(pts[:, 0]).max()) + margin
    half_a = float(np.abs(pts[:, 1]).max()) + margin
    p = Patch.around(grid, d.s, f0, half_s, half_a)
    if p is None:
        return
    e = _Edit(maps, p)
    core = np.zeros(p.shape, np.float32)
    halo = np.zeros(p.shape, np.float32)
    u, v = _local(p, d.s, f0, 0.0)
    ragged = 0.75 + 0.25 * p.fbm(sub_seed(seed, "width"), max(d.length / 8, 4 * p.texel))
    # Cracks close toward their ends.
    taper = np.clip(1.2 - (np.hypot(u, v) / (d.length / 2)) ** 2, 0.3, 1.0)
    for path, width in paths:
        dist = _distance_to_path(p, d.s, f0, path, 3 * width + 2 * p.texel)
        w = width * ragged * taper
        cover = np.minimum(1.0, w / p.texel)
        core = np.maximum(core, smoothstep(w / 2 + p.texel / 2, w / 2 - p.texel / 2, dist) * cover)
        halo = np.maximum(halo, smoothstep(3 * w + p.texel, w / 2, dist))
    e.albedo *= (1.0 - 0.92 * core - 0.2 * halo * (1.0 - core))[..., None]
    e.roughness += (0.95 - e.roughness) * core
    e.metallic *= 1.0 - core
    e.height -= (d.depth * core).astype(np.float32)
    e.commit()


def _crack_path(rng: np.random.Generator, length: float, orientation: float) -> Array:
    """A ragged polyline (Δs, Δarc) of about ``length``, centred, heading ``orientation``."""
    n = 64
    step = length / n
    turn = np.cumsum(rng.normal(0.0, 0.25, n))
    heading = orientation + 0.35 * np.tanh(turn / 2) + rng.normal(0.0, 0.2, n)
    seg = np.stack([np.cos(heading), np.sin(heading)], axis=1) * step
    pts = np.concatenate([[[0.0, 0.0]], np.cumsum(seg, axis=0)])
    return pts - pts[n // 2]


def _distance_to_path(p: Patch, s0: float, f0: float, path: Array, reach: float) -> Array:
    """Distance (m) from the patch's texels to a polyline (Δs, Δarc) from (s0, f0).

    Exact, segment by segment, each only within ``reach`` of it (inf beyond).
    """
    du, dv = p.offsets(s0, f0)
    rows = du[:, 0]
    arc = dv[int(np.argmin(np.abs(rows)))]  # columns sorted by arc near the crack's middle
    dist = np.full(p.shape, np.inf, np.float32)
    for a, b in zip(path[:-1], path[1:], strict=True):
        r0, r1 = np.searchsorted(rows, [min(a[0], b[0]) - reach, max(a[0], b[0]) + reach])
        c0, c1 = np.searchsorted(arc, [min(a[1], b[1]) - reach, max(a[1], b[1]) + reach])
        if r1 <= r0 or c1 <= c0:
            continue
        pu, pv = du[r0:r1] - np.float32(a[0]), dv[r0:r1, c0:c1] - np.float32(a[1])
        ab = (b - a).astype(np.float32)
        t = np.clip((pu * ab[0] + pv * ab[1]) / max(float(ab @ ab), 1e-30), 0.0, 1.0)
        d = np.hypot(pu - t * ab[0], pv - t * ab[1])
        dist[r0:r1, c0:c1] = np.minimum(dist[r0:r1, c0:c1], d)
    return dist


_DEFECTS = {
    "hole": _hole,
    "slot": _slot,
    "crack": _crack,
    "pit": _pit,
    "corrosion": _corrosion,
    "dent": _dent,
}


# --------------------------------------------------------------------------- deposits

_DEPOSIT_LOOK = {
    # colour, second colour, roughness, crust height (m)
    "sediment": (rgb8(126, 110, 88), rgb8(92, 84, 72), 0.95, 0.0002),
    "grease": (rgb8(44, 34, 24), rgb8(70, 54, 34), 0.2, 0.00005),
    "scale": (rgb8(216, 206, 184), rgb8(184, 170, 140), 0.9, 0.0004),
}


def _blocks(grid: AtlasGrid, s_lo: float, s_hi: float, f0: float, half_a: float) -> Iterator[Patch]:
    """Row blocks of the band s_lo..s_hi within ±half_a of fraction f0, to bound memory."""
    r_lo = max(0, math.floor((s_lo - grid.s_start) * grid.px_per_m))
    r_hi = min(grid.height_px, math.ceil((s_hi - grid.s_start) * grid.px_per_m) + 1)
    cols = min(grid.width_px, 2 * math.ceil(half_a / grid.perimeter_m * grid.width_px) + 3)
    step = max(1, _BLOCK_TEXELS // cols)
    for r0 in range(r_lo, r_hi, step):
        yield Patch.window(grid, r0, min(r_hi, r0 + step), f0, half_a)


def _deposit(maps: WallMaps, grid: AtlasGrid, spec: Spec, d: Deposit, seed: int) -> None:
    pipe = spec.pipe
    s_mid = (d.s_start + d.s_end) / 2
    full = d.extent >= 2 * math.pi - 1e-6
    f_lo = perimeter_fraction(pipe, s_mid, d.theta - d.extent / 2)
    f_hi = perimeter_fraction(pipe, s_mid, d.theta + d.extent / 2)
    span_f = 1.0 if full else (f_hi - f_lo) % 1.0 or 1.0
    f_c = f_lo + span_f / 2
    half_a = span_f * grid.perimeter_m / 2
    ramp = min(0.3 * (d.s_end - d.s_start), max(0.01, half_a / 2))
    look = _DEPOSIT_LOOK[d.type]
    # One edge wavelength for the whole deposit, so row blocks join without a seam.
    edge_lam = max(0.02, 0.5 * half_a)
    for p in _blocks(grid, d.s_start - ramp, d.s_end + ramp, f_c, half_a * 1.2):
        _deposit_block(maps, p, d, (f_c, span_f, full, ramp, edge_lam), look, seed)


def _deposit_block(
    maps: WallMaps,
    p: Patch,
    d: Deposit,
    band: tuple[float, float, bool, float, float],
    look: tuple[Array, Array, float, float],
    seed: int,
) -> None:
    """One row block of a deposit: band (centre fraction, span, full ring, end ramp, edge λ)."""
    f_c, span_f, full, ramp, edge_lam = band
    colour, second, rough, crust = look
    s = p.s[:, None]
    half = (span_f * p.perim / 2)[:, None]
    dv = (p.frac[None, :] - f_c) * p.perim[:, None]
    edge = p.fbm(sub_seed(seed, "edge"), edge_lam, finest=0.001)
    if full:
        across = np.ones(p.shape, np.float32)
    else:
        x = np.abs(dv) / (half * (1.0 + 0.12 * edge))
        across = np.clip(1.0 - x * x, 0.0, 1.0)
    along = smoothstep(d.s_start - 0.3 * ramp, d.s_start + ramp, s + 0.3 * ramp * edge)
    along *= smoothstep(d.s_end + 0.3 * ramp, d.s_end - ramp, s - 0.3 * ramp * edge)
    profile = (across * along).astype(np.float32)
    texture = p.fbm(sub_seed(seed, "tex"), 0.03, finest=0.0003)
    thick = d.thickness * np.clip(profile * (0.85 + 0.15 * texture), 0.0, 1.0)
    alpha = smoothstep(0.0, 0.12, profile)
    e = _Edit(maps, p)
    tint = _blend(
        np.broadcast_to(colour, p.shape + (3,)), second, 0.7 * smoothstep(-1.5, 2.0, texture)
    )
    tint *= (0.92 + 0.08 * p.fbm(sub_seed(seed, "fine"), 0.004))[..., None]
    e.coat(alpha, tint, rough, 0.0)
    relief = crust * alpha * p.fbm(sub_seed(seed, "crust"), 0.006, finest=0.0003)
    e.height += (relief - e.height * alpha).astype(np.float32)
    e.displacement += thick.astype(np.float32)
    e.commit()


# --------------------------------------------------------------------------- leaves

_LEAF_COLOURS = np.stack(
    [
        rgb8(118, 78, 42),  # brown
        rgb8(184, 150, 62),  # yellow
        rgb8(108, 106, 46),  # olive
        rgb8(72, 50, 30),  # dark, rotting
        rgb8(160, 92, 40),  # orange-brown
    ]
)


@dataclass(frozen=True)
class LeafPlacement:
    """Where one leaf lies (s, θ around the wall), how it is turned and how it looks."""

    s: float
    theta: float
    angle: float
    length: float
    width: float
    kind: int
    colour: Array
    lift: float
    seed: int

    @property
    def shape(self) -> tuple[float, float, float, int]:
        return (self.angle, self.length, self.width, self.kind)


def leaf_layout(spec: Spec, leaves: Leaves, seed: int) -> list[LeafPlacement]:
    """Every leaf of the spec where it fell, seeded: the wall and the water share them."""
    rng = generator(seed)
    s_end = leaves.s_end if leaves.s_end is not None else spec.pipe.length()
    n = leaves.count
    s = rng.uniform(leaves.s_start, max(s_end, leaves.s_start), n)
    theta = math.pi + rng.uniform(-leaves.spread / 2, leaves.spread / 2, n)
    angle = rng.uniform(0.0, 2 * math.pi, n)
    length = leaves.size * rng.uniform(0.7, 1.3, n)
    width = length * rng.uniform(0.3, 0.55, n)
    kind = rng.integers(0, 3, n)  # 0 ellipse, 1 pointed (lanceolate), 2 broad (ovate)
    colour = _LEAF_COLOURS[rng.integers(0, len(_LEAF_COLOURS), n)] * rng.uniform(0.75, 1.15, (n, 1))
    lift = np.minimum(rng.uniform(0.0004, 0.001, n), 0.1 * length)
    return [
        LeafPlacement(
            float(s[i]),
            float(theta[i]),
            float(angle[i]),
            float(length[i]),
            float(width[i]),
            int(kind[i]),
            colour[i],
            float(lift[i]),
            sub_seed(seed, i),
        )
        for i in range(n)
    ]


def section_point(pipe: Pipe, s: float, theta: float) -> tuple[float, float]:
    """The wall's point at angle θ of the section at s (x right, y up; nominal, not oval)."""
    w, h = section_size_at(pipe, s)
    if pipe.section == "round":
        return 0.5 * w * math.sin(theta), 0.5 * w * math.cos(theta)
    x, y = box_point(np.asarray(perimeter_fraction(pipe, s, theta)), w, h)
    return float(x), float(y)


def under_water(spec: Spec, s: float, theta: float) -> bool:
    """Whether the wall at (s, θ) lies below the surface of the spec's standing water."""
    w = spec.water
    if w is None or s < w.s_start or (w.s_end is not None and s > w.s_end):
        return False
    _, h = section_size_at(spec.pipe, s)
    return section_point(spec.pipe, s, theta)[1] < -h / 2 + w.depth


def paint_leaf(maps: WallMaps, grid: AtlasGrid, leaf: LeafPlacement, f0: float) -> None:
    """One leaf at its s and perimeter fraction f0 of ``grid`` (the wall's or the water's)."""
    half = 0.65 * leaf.length + 2 * grid_texel(grid)
    p = Patch.around(grid, leaf.s, f0, half, half)
    if p is not None:
        _leaf(maps, p, (leaf.s, f0), leaf.shape, (leaf.colour, leaf.lift), leaf.seed)


def _leaves(maps: WallMaps, grid: AtlasGrid, spec: Spec, leaves: Leaves, seed: int) -> None:
    """The leaves on the wall; those that fell on the water float (sim.water paints them)."""
    for leaf in leaf_layout(spec, leaves, seed):
        if not under_water(spec, leaf.s, leaf.theta):
            paint_leaf(maps, grid, leaf, perimeter_fraction(spec.pipe, leaf.s, leaf.theta))


def _leaf_halfwidth(t: Array, kind: int) -> Array:
    """Half-width (fraction of the leaf's width) at t = 0 (base) .. 1 (tip)."""
    t = np.clip(t, 0.0, 1.0)
    if kind == 0:
        return np.sqrt(np.clip(1.0 - (2 * t - 1) ** 2, 0.0, 1.0)) / 2
    if kind == 1:
        return np.maximum(np.sin(np.pi * t**0.7), 0.0) ** 1.2 / 2
    return np.maximum(np.sin(np.pi * t**1.4), 0.0) ** 0.8 / 2


def _leaf(
    maps: WallMaps,
    p: Patch,
    at: tuple[float, float],
    shape: tuple[float, float, float, int],
    look: tuple[Array, float],
    seed: int,
) -> None:
    """One leaf: outline, stalk, midrib and veins, mottled colour, a slight lift."""
    (s0, f0), (angle, length, width, kind), (colour, lift) = at, shape, look
    along, across = _local(p, s0, f0, angle)
    t = along / length + 0.5
    serration = 1.0 + 0.04 * p.noise(sub_seed(seed, "serr"), max(length / 20, 2 * p.texel))
    halfw = width * _leaf_halfwidth(t, kind) * serration
    edge = halfw - np.abs(across)
    blade = np.clip(edge / p.texel + 0.5, 0.0, 1.0) * ((t > 0) & (t < 1))
    stalk_w = max(width * 0.04, p.texel * 0.6)
    stalk = smoothstep(stalk_w, stalk_w / 2, np.abs(across)) * ((t > -0.1) & (t <= 0.02))
    alpha = np.maximum(blade, stalk * min(1.0, stalk_w / p.texel)).astype(np.float32)
    if not np.any(alpha > 0):
        return
    midrib = smoothstep(0.03 * width * (1.2 - t) + p.texel / 2, 0.0, np.abs(across)) * blade
    spacing = length / 9
    phase = (along - 0.9 * np.abs(across)) / spacing
    vein_d = np.abs(phase - np.round(phase)) * spacing
    vein = smoothstep(0.008 * width + p.texel / 2, 0.0, vein_d) * blade
    vein *= smoothstep(0.0, 0.3, edge / np.maximum(halfw, 1e-9))  # veins fade near the rim
    mottle = p.fbm(sub_seed(seed, "mottle"), length / 4, finest=0.0003)
    rim = smoothstep(0.25 * width, 0.0, edge) * blade
    e = _Edit(maps, p)
    base = np.asarray(colour, np.float32) * (1.0 + 0.15 * mottle)[..., None]
    base = _blend(base, np.asarray(colour) * 0.55, rim * 0.6)  # edges dry and darken
    base = _blend(base, np.asarray(colour) * 1.25, np.maximum(midrib, 0.6 * vein))
    base = _blend(base, np.asarray(colour) * 0.7, stalk * (1.0 - blade))
    e.coat(alpha, base, 0.55, 0.0)
    # Drying leaves curl: their edges stand a little higher than the middle.
    curl = 0.7 + 0.3 * np.clip(np.abs(across) / np.maximum(halfw, 1e-9), 0.0, 1.0) ** 2
    leaf_height = 0.0001 * midrib + 0.00004 * vein + 0.00003 * mottle
    e.height += ((leaf_height - e.height) * alpha).astype(np.float32)
    e.displacement += (lift * curl * alpha).astype(np.float32)
    e.commit()


# --------------------------------------------------------------------------- entry


def leaves_seed(paint_seed: int) -> int:
    """The seed of the leaves' layout under the scene's paint seed (the water's too)."""
    return sub_seed(paint_seed, "leaves")


def paint_features(maps: WallMaps, grid: AtlasGrid, spec: Spec, seed: int) -> None:
    """Paint the spec's defects, deposits and leaves onto ``maps`` (in place).

    Order: wall defects, then what lies on the wall (deposits, leaves), then openings
    (holes and slots go through everything).
    """
    openings = [(i, d) for i, d in enumerate(spec.defects) if isinstance(d, Hole | Slot)]
    surface = [(i, d) for i, d in enumerate(spec.defects) if not isinstance(d, Hole | Slot)]
    for i, d in surface:
        _DEFECTS[d.type](maps, grid, spec, d, sub_seed(seed, "defect", i))
    for i, dep in enumerate(spec.deposits):
        _deposit(maps, grid, spec, dep, sub_seed(seed, "deposit", i))
    if spec.leaves is not None:
        _leaves(maps, grid, spec, spec.leaves, leaves_seed(seed))
    for i, d in openings:
        _DEFECTS[d.type](maps, grid, spec, d, sub_seed(seed, "defect", i))
    log.debug("painted %d defects, %d deposits", len(spec.defects), len(spec.deposits))
