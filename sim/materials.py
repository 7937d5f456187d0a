"""Wall material recipes: each builds the maps of one atlas patch from seeded noise.

A recipe takes a :class:`~sim.noise.Patch` (texels and their physical coordinates), the
wall's richness in [0, 1] (how much distinctive detail it shows), an optional base colour
and a seed, and returns a :class:`Surface`. Adding a material is one recipe and one entry
in :data:`MATERIALS`; the scene spec's `wall.material` accepts exactly the registry's names.
Lattices drawn by a recipe (brick courses, formwork boards) have a whole number of cells
around the wall, so the wall stays seamless.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .colour import as_colour, lerp, mix, rgb8, smoothstep
from .noise import Patch, hash_uniform, noise_threshold
from .seeding import sub_seed

Array = np.ndarray


# --------------------------------------------------------------------------- surfaces


@dataclass
class Surface:
    """Maps of one patch while a material is built; albedo is channel-first (3, h, w)."""

    albedo: Array
    roughness: Array
    metallic: Array
    height: Array

    @classmethod
    def plain(
        cls, shape: tuple[int, int], colour: Array, roughness: float, metallic: float
    ) -> Surface:
        return cls(
            np.broadcast_to(as_colour(colour), (3, *shape)).copy(),
            np.full(shape, roughness, np.float32),
            np.full(shape, metallic, np.float32),
            np.zeros(shape, np.float32),
        )

    def coat(self, alpha: Array, colour: Array, roughness: float | Array, metallic: float) -> None:
        """Lay a layer (dirt, rust, salts) over the surface with coverage ``alpha``."""
        alpha = np.asarray(alpha, np.float32)
        self.albedo = mix(self.albedo, colour, alpha)
        self.roughness += (roughness - self.roughness) * alpha
        self.metallic += (np.float32(metallic) - self.metallic) * alpha

    def shade(self, factor: Array) -> None:
        """Multiply the albedo by a per-texel factor."""
        self.albedo *= np.asarray(factor, np.float32)


MaterialFn = Callable[[Patch, float, Array | None, int], Surface]


def _base(default: Array, override: Array | None) -> Array:
    return np.asarray(default if override is None else override, np.float32)


def feature_weight(rich: float) -> float:
    """How much of the distinctive detail (specks, stains, chips) a richness shows: ~0 when poor."""
    return float(smoothstep(0.12, 0.85, np.float32(rich)))


def _film(p: Patch, surf: Surface, rich: float, colour: Array, seed: int) -> None:
    """A biofilm/silt film that evens out poor walls (a real cause of texture-poor video)."""
    alpha = lerp(0.6, 0.0, smoothstep(0.0, 0.8, np.float32(rich)))
    if alpha <= 0.0:
        return
    film = as_colour(colour) * (1.0 + 0.04 * p.fbm(sub_seed(seed, "film"), 0.2, finest=0.01))
    surf.albedo = mix(surf.albedo, film, np.full(p.shape, alpha, np.float32))


def _stains(p: Patch, surf: Surface, rich: float, seed: int) -> None:
    """Grime clouds and drip streaks running down the wall (around it, from the top)."""
    grime = p.fbm(sub_seed(seed, "grime"), 0.3, finest=0.006)
    surf.shade(1.0 - lerp(0.03, 0.22, rich) * smoothstep(-0.8, 1.5, grime))
    drip = p.fbm(sub_seed(seed, "drip"), 0.015, finest=0.002, stretch=1 / 6)
    alpha = smoothstep(0.8, 2.4, drip) * 0.3 * feature_weight(rich)
    surf.coat(alpha, rgb8(62, 52, 40), 0.85, 0.0)


def service_weight(rich: float, perimeter: float) -> float:
    """How much a drain or sewer wall in service is soiled (colonies, damp, lime).

    Graded like :func:`feature_weight` but fuller by medium richness: 000's pipes were
    "relatively simple" yet reconstructable because "attachments, defects and colour
    changes exist in serving sewage or drainage pipes" (000, section 4). The blotches are
    centimetres across, the scale of drains and wells; small-bore pipes (below ~60 mm,
    the videoscope presets) keep their material's own texture, so the ramp runs over
    perimeters of 0.2-0.5 m.
    """
    size = smoothstep(0.2, 0.5, np.float32(perimeter))
    return float(smoothstep(0.1, 0.7, np.float32(rich)) * size)


def _colonies(
    p: Patch,
    surf: Surface,
    weight: float,
    colour: Array,
    seed: int,
    where: float | Array = 1.0,
    opacity: float = 0.55,
) -> None:
    """Clustered blotches 3-30 mm across: biofilm, mould or flocculent dirt on the wall.

    This is the scale a 360° camera resolves a few decimetres away (a pixel is 1-2 mm at
    1920 px), so in a plain pipe these, not sand grains, are what features lock on to.
    ``weight`` sets how many (a pipe with few colonies has few, each still plain to see);
    ``where`` thins them out by place; ``opacity`` is a blotch's typical cover (thin
    films 0.5, caked dirt more). Each blotch is mottled and darker at its core.
    """
    if weight <= 0.0:
        return
    mottle = p.fbm(sub_seed(seed, "col_mottle"), 0.012, finest=0.0015)
    strength = np.clip(opacity + 0.25 * mottle, 0.2, 0.95) * (0.5 + 0.5 * weight) * where
    dark = as_colour(colour) * 0.55
    for i, (lam, cov) in enumerate(((0.08, 0.05), (0.03, 0.08), (0.012, 0.1), (0.005, 0.08))):
        blot = p.spots(sub_seed(seed, "colony", i), lam, cov * weight, clump=0.9)
        tone = mix(as_colour(colour), dark, smoothstep(0.3, 1.0, blot))
        surf.coat(blot * strength, tone, 0.9, 0.0)


def _silt(p: Patch, surf: Surface, weight: float, colour: Array, seed: int) -> None:
    """A thin silt film mottled at the millimetre scale, with fine sediment specks, over
    the whole wetted wall of a drain in service: between the colonies a plain plastic
    wall shows only its die lines, which run along the pipe (along every stereo baseline
    of a camera pushed through it) and so give depth nothing to match."""
    if weight <= 0.0:
        return
    mottle = smoothstep(-0.8, 1.4, p.fbm(sub_seed(seed, "silt"), 0.006, finest=0.0008))
    surf.coat(0.4 * weight * mottle, colour, 0.8, 0.0)
    specks = p.spots(sub_seed(seed, "silt_specks"), 0.002, 0.15 * weight, clump=0.5)
    surf.coat(0.7 * specks, as_colour(colour) * 0.7, 0.85, 0.0)


def _damp(p: Patch, surf: Surface, weight: float, seed: int) -> None:
    """Damp patches: broad darker clouds where the wall holds water."""
    damp = smoothstep(0.0, 1.4, p.fbm(sub_seed(seed, "damp"), 0.6, finest=0.03))
    surf.shade(1.0 - 0.3 * weight * damp)


_SCRATCH_CELL_S = 0.15  # m along s: one candidate scratch per cell
_SCRATCH_CELL_A = 0.05  # m around


def _scratches(
    p: Patch,
    surf: Surface,
    density: float,
    seed: int,
    colour: Array,
    depth: float,
    metallic: float,
    roughness: float,
) -> None:
    """Straight scratches (rods, pigs, cable), mostly along s, some on helices.

    Each cell of a lattice fixed on the wall holds at most one scratch, drawn from a hash
    of the cell, so row chunks agree and the wall wraps (whole cells around).
    """
    if density <= 0.0:
        return
    g = p.grid
    n_a = max(1, round(g.perimeter_m / _SCRATCH_CELL_A))
    reach = 0.15  # longest half-length
    k = np.arange(
        math.floor((p.s[0] - reach) / _SCRATCH_CELL_S),
        math.floor((p.s[-1] + reach) / _SCRATCH_CELL_S) + 1,
    )
    kk, mm = np.meshgrid(k, np.arange(n_a), indexing="ij")
    u = [hash_uniform(sub_seed(seed, "scr", i), kk, mm).ravel() for i in range(7)]
    for c in np.flatnonzero(u[0] < density):
        helix = u[3][c] > 0.75
        angle = (
            (u[3][c] - 0.5) * 0.2 if not helix else (0.3 + 0.9 * u[6][c]) * np.sign(u[1][c] - 0.5)
        )
        _scratch(
            p,
            surf,
            ((kk.ravel()[c] + u[1][c]) * _SCRATCH_CELL_S, (mm.ravel()[c] + u[2][c]) / n_a),
            (float(angle), 0.02 + 0.28 * u[4][c] ** 2, 0.00005 + 0.0003 * u[5][c] ** 2),
            (colour, depth, metallic, roughness),
        )


def _scratch(
    p: Patch,
    surf: Surface,
    centre: tuple[float, float],
    shape: tuple[float, float, float],
    look: tuple[Array, float, float, float],
) -> None:
    """One scratch: centre (s, fraction), (angle from s, length, width), (colour, depth, ...)."""
    (s_c, f_c), (angle, length, width), (colour, depth, metallic, roughness) = centre, shape, look
    ca, sa = math.cos(angle), math.sin(angle)
    half_s = abs(ca) * length / 2 + width
    half_a = abs(sa) * length / 2 + width
    rows = np.flatnonzero(np.abs(p.s - s_c) <= half_s)
    if len(rows) == 0:
        return
    w = p.grid.width_px
    per = float(p.perim[rows].min())
    j_lo = math.floor((f_c - half_a / per) * w)
    cols = np.arange(j_lo, math.ceil((f_c + half_a / per) * w) + 1)
    cols = cols[:w]
    r = slice(int(rows[0]), int(rows[-1]) + 1)
    du = (p.s[r] - s_c)[:, None]
    dv = ((cols + 0.5) / w - f_c)[None, :] * p.perim[r][:, None]
    along = du * ca + dv * sa
    across = np.abs(-du * sa + dv * ca)
    t = p.texel
    line = smoothstep(width / 2 + t / 2, max(width / 2 - t / 2, 0.0), across)
    line *= min(1.0, width / t) * smoothstep(length / 2, length * 0.3, np.abs(along))
    line = line.astype(np.float32)
    c = np.mod(cols, w)
    sub = Surface(
        surf.albedo[:, r][:, :, c],
        surf.roughness[r][:, c],
        surf.metallic[r][:, c],
        surf.height[r][:, c],
    )
    sub.coat(line, colour, roughness, metallic)
    surf.albedo[:, r, c] = sub.albedo
    surf.roughness[r, c] = sub.roughness
    surf.metallic[r, c] = sub.metallic
    surf.height[r, c] = sub.height - depth * line


# --------------------------------------------------------------------------- brick

_BRICK_PALETTE = np.stack(
    [
        rgb8(158, 60, 44),  # red
        rgb8(182, 86, 54),  # orange red
        rgb8(196, 112, 68),  # orange
        rgb8(128, 68, 48),  # brown
        rgb8(98, 54, 42),  # dark brown
        rgb8(64, 40, 36),  # burnt
        rgb8(186, 146, 104),  # buff
    ]
)
_BRICK_WEIGHTS = np.array([0.26, 0.2, 0.12, 0.18, 0.1, 0.06, 0.08])
_BRICK_LENGTH = 0.215
_BRICK_HEIGHT = 0.065
_MORTAR = 0.010


@dataclass
class _Bond:
    """Where each texel lies in the brickwork."""

    course: Array  # (h, w) course index along s
    brick: Array  # (h, w) brick index in its course, 0..n-1
    along: Array  # (h, w) position along the brick, 0..1
    d_bed: Array  # (h, w) distance (m) from the bed joints' edge, > 0 on the brick
    d_head: Array  # (h, w) distance (m) from the head joints' edge


def _bond(p: Patch, seed: int) -> _Bond:
    """Stretcher bond: courses at constant s, half-brick offset, whole bricks per course."""
    course = _BRICK_HEIGHT + _MORTAR
    pitch = _BRICK_LENGTH + _MORTAR
    # Hand-laid courses and joints wander by a few millimetres.
    s = p.s[:, None] + 0.002 * p.fbm(sub_seed(seed, "ws"), 0.4, finest=0.025)
    k = np.floor(s / course).astype(np.int64)
    d_bed = course / 2 - np.abs(s - (k + 0.5) * course) - _MORTAR / 2
    g = p.grid
    perim = np.interp((k + 0.5) * course, g.row_s(), np.asarray(g.row_perimeter, np.float64))
    n = np.maximum(1.0, np.rint(perim / pitch))
    offset = 0.5 * (k & 1) + 0.06 * (hash_uniform(sub_seed(seed, "bond"), k) - 0.5)
    wander = 0.003 * p.fbm(sub_seed(seed, "wa"), 0.4, finest=0.025) / p.perim[:, None]
    u = (p.frac[None, :] + wander) * n - offset
    m = np.floor(u)
    d_head = (0.5 - np.abs(u - m - 0.5)) * perim / n - _MORTAR / 2
    return _Bond(
        k,
        np.mod(m, n).astype(np.int64),
        (u - m).astype(np.float32),
        d_bed.astype(np.float32),
        d_head.astype(np.float32),
    )


def brick_hash(bond: _Bond, seed: int) -> Array:
    """A uniform [0, 1) value per brick, looked up per texel (hashing each texel is slow)."""
    k0 = int(bond.course.min())
    k = np.arange(k0, int(bond.course.max()) + 1)[:, None]
    m = np.arange(int(bond.brick.max()) + 1)[None, :]
    return hash_uniform(seed, k, m)[bond.course - k0, bond.brick]


def _brick_faces(bond: _Bond, rich: float, colour: Array | None, seed: int) -> Array:
    """Per-brick colours (3, h, w): a fired-clay palette, darker flashed ends."""
    h1, h2, h3 = (brick_hash(bond, sub_seed(seed, name)) for name in ("c1", "c2", "c3"))
    cum = np.cumsum(_BRICK_WEIGHTS) / _BRICK_WEIGHTS.sum()
    pick = np.minimum(np.searchsorted(cum, h1), len(cum) - 1)
    palette = _BRICK_PALETTE
    mean = (_BRICK_WEIGHTS[:, None] * palette).sum(0) / _BRICK_WEIGHTS.sum()
    if colour is not None:
        palette = np.clip(palette * (colour / mean), 0, 1)
        mean = colour
    spread = lerp(0.08, 1.0, rich)
    face = as_colour(mean) + (palette.T.astype(np.float32)[:, pick] - as_colour(mean)) * spread
    face *= 1.0 + 0.25 * spread * (h2 - 0.5)
    # Kiln flashing darkens one end of some bricks.
    end = np.clip((bond.along - 0.5) * np.where(h3 > 0.85, 2.0, -2.0), 0, 1)
    face *= 1.0 - 0.4 * spread * (h3 > 0.7) * end
    return face


def _brick(p: Patch, rich: float, colour: Array | None, seed: int) -> Surface:
    """Stretcher-bond brickwork: fired-clay faces, recessed mortar, chips, salts, grime."""
    bond = _bond(p, seed)
    t = p.texel
    relief = p.fbm(sub_seed(seed, "relief"), 0.02)
    detail = p.fbm(sub_seed(seed, "detail"), 0.012, finest=0.001)
    d_edge = np.minimum(bond.d_bed, bond.d_head) + 0.0006 * relief
    # Chipped edges and corners: the brick is broken off where noise is high near an edge.
    corner = smoothstep(0.015, 0.0, np.maximum(bond.d_bed, bond.d_head))
    feat = feature_weight(rich)
    reach = 0.008 * feat * np.maximum(detail - 0.4, 0)
    reach += 0.014 * feat * corner * smoothstep(-0.2, 0.6, detail)
    in_brick = smoothstep(-t / 2, t / 2, d_edge)
    chipped = in_brick * smoothstep(t / 2, -t / 2, d_edge - reach)

    face = _brick_faces(bond, rich, colour, seed)
    cloud = p.fbm(sub_seed(seed, "cloud"), 0.08, finest=0.004)
    face *= 1.0 + lerp(0.02, 0.1, rich) * cloud + lerp(0.01, 0.08, rich) * detail
    face *= 1.0 + lerp(0.01, 0.05, rich) * relief  # the clay's grain, down to the texel
    # Grime on poor walls makes the mortar nearly the colour of the bricks.
    mortar = rgb8(176, 166, 146)
    mortar = mortar + (_base(rgb8(120, 70, 52), colour) * 0.9 - mortar) * lerp(0.6, 0.0, rich)
    mortar_col = as_colour(mortar) * (1.0 + 0.1 * relief)
    # Broken-off corners and edges: a hollow of rough clay, dust and mortar smears.
    broken = (face * 0.5 + as_colour(mortar) * 0.35) * (0.9 + 0.15 * relief)
    surf = Surface(
        mix(mix(mortar_col, face, in_brick), broken, chipped * 0.7),
        (0.95 - 0.06 * in_brick + 0.03 * relief).astype(np.float32),
        np.zeros(p.shape, np.float32),
        np.zeros(p.shape, np.float32),
    )
    # Iron specks and sand grains in the clay.
    for i, (lam, cov) in enumerate([(0.004, 0.008), (0.002, 0.03), (0.001, 0.035)]):
        specks = p.spots(sub_seed(seed, "speck", i), lam, cov * feat)
        surf.coat(specks * in_brick * 0.85, rgb8(45, 30, 26), 0.9, 0.0)
    sand = p.spots(sub_seed(seed, "sand"), 0.0015, 0.03 * feat)
    surf.coat(sand * 0.45, rgb8(212, 196, 166), 0.95, 0.0)
    # Efflorescence: salts seep from the joints and bloom onto the bricks.
    seep = p.fbm(sub_seed(seed, "eff"), 0.015, finest=0.002, stretch=1 / 2)
    bloom = smoothstep(1.2, 3.4, seep + 1.5 * smoothstep(0.015, 0.0, d_edge) + 0.6 * cloud)
    bloom *= 0.45 * feat * (0.75 + 0.25 * detail)
    surf.coat(bloom, rgb8(226, 222, 210), 0.95, 0.0)
    # Pores and pits in the brick faces.
    pits = p.spots(sub_seed(seed, "pits"), 0.003, 0.015 * feat) * in_brick
    surf.shade(1.0 - 0.55 * pits)
    _stains(p, surf, rich, seed)
    _film(p, surf, rich, _base(rgb8(104, 72, 56), colour), seed)

    recess = lerp(0.0008, 0.004, rich)
    tilt = 0.0004 * (brick_hash(bond, sub_seed(seed, "tilt")) - 0.5)
    surf.height = (
        0.00015 * relief
        + (in_brick - 1.0) * recess
        + in_brick * tilt
        - chipped * 0.0015
        + 0.00006 * detail
        - 0.0003 * pits
    ).astype(np.float32)
    return surf


# --------------------------------------------------------------------------- pvc


def _pvc(p: Patch, rich: float, colour: Array | None, seed: int) -> Surface:
    """Smooth light-grey plastic: die lines along s, dirt blotches, drops, scratches."""
    base = _base(rgb8(204, 204, 198), colour)
    surf = Surface.plain(p.shape, base, 0.3, 0.0)
    # Extrusion die lines: constant along s.
    die = p.fbm(sub_seed(seed, "die"), 0.004, finest=0.0002, stretch=2000.0)
    tone = p.fbm(sub_seed(seed, "tone"), 0.4, finest=0.01)
    surf.shade(1.0 + lerp(0.006, 0.02, rich) * die + 0.02 * tone)
    surf.height = (0.0000015 * die).astype(np.float32)
    surf.roughness += 0.03 * die + 0.06 * tone
    # Dirt blotches with mottled insides; richer walls are dirtier.
    feat = feature_weight(rich)
    dirt = p.fbm(sub_seed(seed, "dirt"), 0.08, finest=0.0005)
    level = lerp(1.6, 0.7, rich)
    alpha = smoothstep(level, level + 0.6, dirt) * (0.6 + 0.4 * smoothstep(level, level + 2, dirt))
    surf.coat(alpha * 0.8 * feat, rgb8(118, 102, 82), 0.7, 0.0)
    # Grit and dried splashes, thickest in and around the blotches.
    grit = p.spots(sub_seed(seed, "grit"), 0.0012, 0.06 * feat, clump=0.7)
    surf.coat(grit * np.clip(alpha * 2 + 0.4, 0, 1), rgb8(70, 60, 48), 0.8, 0.0)
    # Dried drops: a faint film with a darker rim where the dirt gathered as they dried.
    splash = p.spots(sub_seed(seed, "splash"), 0.006, 0.03 * feat, clump=1.0)
    surf.coat(splash * 0.3, rgb8(150, 130, 100), 0.6, 0.0)
    surf.coat(4.0 * splash * (1.0 - splash) * 0.5, rgb8(96, 82, 62), 0.6, 0.0)
    # Tide mark: water leaves a dirtier band along the bottom.
    bottom = np.cos(2 * math.pi * (p.frac - 0.5))[None, :]
    tide = smoothstep(0.8, 0.95, bottom + 0.04 * p.fbm(sub_seed(seed, "tide"), 0.05, finest=0.005))
    surf.coat(tide * 0.3 * feat, rgb8(140, 120, 90), 0.5, 0.0)
    # Flocculent dirt stuck to the wall (000's drain: dark brown), thickest toward the invert.
    serv = service_weight(rich, p.grid.perimeter_m)
    where = 0.6 + 0.4 * smoothstep(-0.5, 0.9, bottom)
    _colonies(p, surf, serv, rgb8(58, 46, 34), seed, where, opacity=0.85)
    _silt(p, surf, serv, rgb8(92, 80, 62), seed)
    light = np.clip(base * 1.15 + 0.06, 0, 1)
    _scratches(p, surf, 0.8 * feat, seed, light, 0.00001, 0.0, 0.45)
    return surf


# --------------------------------------------------------------------------- cement

_AGGREGATE = np.stack(
    [
        rgb8(196, 192, 184),
        rgb8(150, 132, 110),
        rgb8(92, 90, 88),
        rgb8(170, 120, 96),
        rgb8(214, 206, 190),
        rgb8(120, 118, 114),
        rgb8(176, 160, 130),
    ]
).T.astype(np.float32)
_CEMENT = rgb8(152, 150, 144)


def _aggregate(
    p: Patch, surf: Surface, exposure: Array, tint: Array, relief: Array, seed: int
) -> None:
    """Pebbles at two sizes, domed, with a shadowed gap around each, where exposed."""
    for i, (size, radius, warp) in enumerate(((0.016, 0.34, 0.07), (0.006, 0.3, 0.04))):
        # Warping the distance makes pebbles irregular rather than discs.
        f1 = p.cells(sub_seed(seed, "agg", i), size) + warp * relief
        # One colour per pebble (the cell's value), with a little grain.
        tone = p.cells(sub_seed(seed, "agg", i), size, kind="CellValue") - 1.0 + 0.1 * relief
        edge = 0.7 * p.texel / size + 0.02
        pebble = smoothstep(radius + edge, radius - edge, f1)
        rim = np.clip(smoothstep(radius + 0.1, radius, f1) - pebble, 0, 1)
        pos = np.clip(0.5 + 0.5 * tone, 0, 0.999) * (_AGGREGATE.shape[1] - 1)
        lo = np.floor(pos).astype(np.int64)
        col = mix(_AGGREGATE[:, lo], _AGGREGATE[:, lo + 1], (pos - lo).astype(np.float32))
        surf.shade(1.0 - 0.3 * rim * exposure)
        surf.coat(pebble * exposure, col * tint * (0.92 + 0.08 * relief), 0.75, 0.0)
        dome = np.clip(1.0 - (f1 / radius) ** 2, 0, 1)
        surf.height += (0.05 * size * dome * pebble * exposure).astype(np.float32)


def _cement(p: Patch, rich: float, colour: Array | None, seed: int) -> Surface:
    """Grey concrete: sand, exposed aggregate, bug holes, formwork seams, water stains."""
    base = _base(_CEMENT, colour)
    tint = as_colour(base / _CEMENT)
    feat = feature_weight(rich)
    surf = Surface.plain(p.shape, base, 0.9, 0.0)
    relief = p.fbm(sub_seed(seed, "relief"), 0.006)
    mottle = p.fbm(sub_seed(seed, "mottle"), 0.25, finest=0.002)
    surf.shade(1.0 + lerp(0.03, 0.12, rich) * mottle + lerp(0.01, 0.07, rich) * relief)
    # Eroded patches expose the aggregate; smooth poor walls show almost none.
    exposure = feat * smoothstep(-0.6, 1.0, p.fbm(sub_seed(seed, "exp"), 0.3, finest=0.01))
    _aggregate(p, surf, exposure, tint, relief, seed)
    # Sand grains, light and dark, from one field.
    grains = p.noise(sub_seed(seed, "sand"), 0.0012)
    light = smoothstep(noise_threshold(lerp(0.02, 0.08, rich)), 1.0, grains) ** 0.3
    dark = smoothstep(noise_threshold(lerp(0.01, 0.06, rich)), 1.0, -grains) ** 0.3
    surf.coat(light * lerp(0.1, 0.5, rich), as_colour(rgb8(204, 200, 190)) * tint, 0.9, 0.0)
    surf.coat(dark * lerp(0.1, 0.5, rich), as_colour(rgb8(78, 76, 72)) * tint, 0.9, 0.0)
    # Pores (bug holes): dark dips.
    for i, (lam, cov) in enumerate([(0.006, 0.006), (0.0018, 0.02)]):
        pore = p.spots(sub_seed(seed, "pore", i), lam, cov * lerp(0.1, 1.0, feat))
        surf.shade(1.0 - lerp(0.25, 0.7, rich) * pore)
        surf.height -= (lam * 0.12 * pore).astype(np.float32)
    # Formwork: board seams along s (a whole number of boards around), banding along s.
    boards = np.maximum(1, np.rint(p.perim / 0.15))[:, None]
    x = p.frac[None, :] * boards + float(hash_uniform(sub_seed(seed, "boards"), np.zeros(1))[0])
    seam = (0.5 - np.abs(x - np.floor(x) - 0.5)) * p.perim[:, None] / boards
    seam_line = smoothstep(0.0012 + p.texel / 2, 0.0, seam + 0.0005 * relief)
    surf.shade(1.0 - 0.25 * feat * seam_line)
    band = p.fbm(sub_seed(seed, "band"), 0.04, finest=0.003, stretch=1e-6)
    trowel = p.fbm(sub_seed(seed, "trowel"), 0.03, finest=0.003, twist=0.7, stretch=5.0)
    surf.shade(1.0 + lerp(0.01, 0.04, rich) * band + 0.04 * feat * trowel)
    surf.height += (0.00015 * relief + 0.0001 * trowel + 0.0002 * seam_line).astype(np.float32)
    _stains(p, surf, rich, seed)
    serv = service_weight(rich, p.grid.perimeter_m)
    if serv > 0.0:
        _damp(p, surf, serv, seed)
        _colonies(p, surf, serv, rgb8(84, 88, 74), seed)
        # Lime blooms: white salts where water seeps through.
        lime = p.fbm(sub_seed(seed, "lime"), 0.05, finest=0.002)
        surf.coat(smoothstep(1.3, 2.3, lime) * 0.7 * serv, rgb8(226, 224, 214), 0.95, 0.0)
    rust = p.fbm(sub_seed(seed, "rustdrip"), 0.02, finest=0.002, stretch=1 / 6)
    surf.coat(smoothstep(1.8, 2.8, rust) * 0.45 * feat, rgb8(140, 98, 66), 0.9, 0.0)
    surf.roughness += 0.04 * relief
    return surf


# --------------------------------------------------------------------------- metals


def _copper(p: Patch, rich: float, colour: Array | None, seed: int) -> Surface:
    """Drawn copper tube: streaks along s, tarnish, cuprous-oxide patches, verdigris."""
    base = _base(np.array([0.80, 0.42, 0.24], np.float32), colour)
    feat = feature_weight(rich)
    # Tubes in service are tarnished, not polished: a rough metal that scatters LED light
    # back toward the lens (a mirror-like tube shows only thin glints).
    surf = Surface.plain(p.shape, base, 0.38, 1.0)
    # Drawing marks: fine streaks along s from the die.
    draw = p.fbm(sub_seed(seed, "draw"), 0.0015, finest=0.0001, stretch=80.0)
    surf.shade(1.0 + lerp(0.005, 0.03, rich) * draw)
    # Kept faint: on a metal seen at grazing angles, roughness streaks read as spokes.
    surf.roughness += 0.01 * draw
    surf.height = (0.000001 * draw).astype(np.float32)
    # Tarnish: the metal darkens toward rose-brown in broad clouds.
    tarnish = smoothstep(-1.2, 1.5, p.fbm(sub_seed(seed, "tarnish"), 0.15, finest=0.002))
    dull = base * np.array([0.55, 0.42, 0.38], np.float32)
    # Fine mottling of the film (mm scale) gives a videoscope something to match on. The
    # film never vanishes entirely, so the mottle is not clipped away where the broad
    # tarnish is light (that left texture-poor stretches of bare copper).
    mottle = p.fbm(sub_seed(seed, "mottle"), 0.004, finest=0.0002)
    amp = lerp(0.04, 0.25, rich)
    film = np.clip(amp + tarnish * lerp(0.25, 0.5, rich) + amp * mottle, 0.0, 1.0)
    surf.albedo = mix(surf.albedo, dull, film)
    # Oxide specks: dark dots a few tenths of a mm across, in clusters.
    specks = p.spots(sub_seed(seed, "specks"), 0.0012, 0.05 * feat, clump=0.6)
    surf.albedo = mix(surf.albedo, base * np.array([0.3, 0.22, 0.2], np.float32), 0.8 * specks)
    # The tarnish film is a thin oxide: partly diffuse, rougher than bare metal.
    surf.metallic = (surf.metallic * (1.0 - 0.6 * film)).astype(np.float32)
    surf.roughness += 0.08 * film
    # Cuprous oxide: dull brown, non-metal, rougher, with a grainy inside.
    ox = p.fbm(sub_seed(seed, "oxide"), 0.06, finest=0.0003)
    level = lerp(1.9, 0.7, rich)
    alpha = smoothstep(level, level + 0.6, ox)
    grain = p.fbm(sub_seed(seed, "ox_grain"), 0.01)
    tone = mix(as_colour(rgb8(112, 58, 38)), rgb8(62, 38, 30), smoothstep(-0.8, 1.0, grain))
    surf.coat(alpha * lerp(0.4, 0.95, rich), tone, 0.75, 0.0)
    surf.height += (0.00002 * alpha * grain).astype(np.float32)
    # Green patina (verdigris): crusty irregular patches inside the oxide.
    verd = p.fbm(sub_seed(seed, "patina"), 0.008, finest=0.0003) + 2.0 * alpha - 3.3 + 0.6 * feat
    green = smoothstep(0.0, 0.5, verd) * feat
    green_col = mix(as_colour(rgb8(88, 140, 112)), rgb8(150, 180, 160), smoothstep(0.3, 1.5, grain))
    surf.coat(green * 0.9, green_col, 0.9, 0.0)
    surf.height += (0.00003 * green).astype(np.float32)
    _scratches(p, surf, 0.3 * feat, seed, np.clip(base * 1.08, 0, 1), 0.000005, 1.0, 0.12)
    return surf


def _stainless(p: Patch, rich: float, colour: Array | None, seed: int) -> Surface:
    """Turned stainless steel: feed lines around the wall, smudges, tea staining."""
    base = _base(np.array([0.58, 0.57, 0.55], np.float32), colour)
    feat = feature_weight(rich)
    surf = Surface.plain(p.shape, base, 0.3, 1.0)
    # Turning marks: feed lines at constant s with varying depth, plus chatter bands.
    feed = 0.00025
    lines = p.fade(1e9, feed) * np.cos(2 * math.pi * p.s[:, None] / feed).astype(np.float32)
    depth = 1.0 + 0.5 * p.fbm(sub_seed(seed, "feed"), 0.004, finest=0.001, stretch=1e-6)
    chatter = p.fbm(sub_seed(seed, "chatter"), 0.01, finest=0.0003, stretch=1e-6)
    marks = lines * depth + 0.7 * chatter
    surf.shade(1.0 + lerp(0.002, 0.03, rich) * marks)
    surf.roughness += lerp(0.005, 0.06, rich) * marks
    surf.height = (lerp(0.0000003, 0.000002, rich) * marks).astype(np.float32)
    # Smudges: oily patches raise roughness and dull the metal.
    level = lerp(2.0, 0.6, rich)
    smudge = smoothstep(level, level + 0.8, p.fbm(sub_seed(seed, "smudge"), 0.05, finest=0.0005))
    surf.roughness += lerp(0.05, 0.3, rich) * smudge
    surf.shade(1.0 - lerp(0.02, 0.25, rich) * smudge)
    # Tea staining: sparse clusters of small brown freckles.
    stain = p.spots(sub_seed(seed, "tea"), 0.003, 0.015 * feat, clump=1.0)
    surf.coat(stain * 0.7, rgb8(128, 96, 64), 0.7, 0.0)
    _scratches(p, surf, 0.4 * feat, seed, np.clip(base * 1.1, 0, 1), 0.000003, 1.0, 0.15)
    return surf


def _corroded_steel(p: Patch, rich: float, colour: Array | None, seed: int) -> Surface:
    """Steel under rust: a patchwork of rust tones, cracked scale flakes, pits, bare spots."""
    steel = _base(np.array([0.2, 0.2, 0.21], np.float32), colour)
    feat = feature_weight(rich)
    surf = Surface.plain(p.shape, steel, 0.4, 0.9)
    # Rust tones in a patchwork; poor walls have one even layer.
    t1 = p.fbm(sub_seed(seed, "rust1"), 0.08, finest=0.001)
    t2 = p.fbm(sub_seed(seed, "rust2"), 0.03, gain=0.6)
    var = lerp(0.06, 1.0, rich)
    rust = mix(as_colour(rgb8(138, 68, 34)), rgb8(84, 42, 24), smoothstep(-1.5, 1.5, t1) * var)
    rust = mix(rust, rgb8(172, 110, 50), smoothstep(0.3, 1.8, t2) * var)
    bare = smoothstep(2.0, 2.4, p.fbm(sub_seed(seed, "cover"), 0.05, finest=0.001)) * feat
    surf.coat(1.0 - bare, rust, 0.9, 0.0)
    surf.roughness += 0.05 * t2
    # Scale flakes: Voronoi plates; cracks between some of them, some lifted mill scale.
    edge = p.cells(sub_seed(seed, "flake"), 0.008, kind="Distance2Sub") + 0.08 * t2
    width = 0.7 * p.texel / 0.008 + 0.03
    crack = smoothstep(width, 0.0, edge) * smoothstep(-0.5, 0.8, t1 + 0.5 * t2)
    flake = p.fbm(sub_seed(seed, "flake_v"), 0.006, finest=0.002)
    # Flake edges are torn: the fine rust grain breaks them up.
    lifted = smoothstep(0.7, 1.1, flake + 0.35 * t2) * (1.0 - bare) * feat
    surf.coat(crack * 0.85 * feat * (1.0 - bare), rgb8(38, 24, 18), 0.95, 0.0)
    surf.coat(lifted * 0.5, rgb8(60, 40, 30), 0.7, 0.0)
    pit = p.spots(sub_seed(seed, "pit"), 0.003, 0.02 * feat, clump=0.8)
    surf.shade((1.0 - 0.7 * pit) * (1.0 + lerp(0.02, 0.12, rich) * t2))
    surf.height = (0.00012 * t2 + 0.0002 * lifted - 0.0003 * pit - 0.0001 * crack).astype(
        np.float32
    )
    return surf


@dataclass(frozen=True)
class Material:
    """A wall material: its recipe and a few words on what it looks like."""

    recipe: MaterialFn
    summary: str


MATERIALS: dict[str, Material] = {
    "brick": Material(_brick, "stretcher-bond brickwork"),
    "pvc": Material(_pvc, "light-grey plastic"),
    "cement": Material(_cement, "concrete with exposed aggregate"),
    "copper": Material(_copper, "tarnished drawn copper tube"),
    "stainless": Material(_stainless, "turned stainless steel"),
    "corroded_steel": Material(_corroded_steel, "steel under rust and scale"),
}
