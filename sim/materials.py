"""Procedural wall materials: seeded, seamless, band-limited maps in physical units.

Every map is a function of the physical position on the wall, (s, arc position), so the
same wall at 5 or 20 px/mm shows the same bricks and stains: the atlas resolution only
decides which of the finest details are resolved (octaves finer than about two texels are
dropped, so nothing aliases). Noise is sampled in 3D on the cylinder
(R cos φ, R sin φ, s) with R = perimeter / 2π, which makes every map seamless around the
pipe; lattices (brick courses, formwork boards) have an integer count around the wall.

Coarse octaves are sampled on a coarser lattice of the same (s, fraction) grid and
interpolated (Catmull-Rom), so a many-octave field costs about two full-resolution noise
evaluations instead of one per octave. The wall is built in row chunks to bound memory.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np
import pyfastnoiselite.pyfastnoiselite as fnl

from .atlas import AtlasGrid
from .spec import Wall

log = logging.getLogger(__name__)

# Octaves are placed on a lattice with at least this many samples per wavelength; Voronoi
# distances have kinks, so they get more.
_SAMPLES_PER_WAVELENGTH = 4.0
_CELL_SAMPLES = 8.0
# Standard deviation of one octave of 3D Perlin noise from FastNoise Lite. Perlin costs half
# as much as OpenSimplex2 here, and the octaves' random offsets hide its lattice.
_PERLIN_STD = 0.26
_CHUNK_TEXELS = 1 << 19

Array = np.ndarray


@dataclass
class WallMaps:
    """Texture maps of the wall atlas (rows along s, columns around the wall)."""

    albedo: Array  # (H, W, 3) float32, linear RGB in [0, 1]
    roughness: Array  # (H, W) float32 in [0, 1]
    metallic: Array  # (H, W) float32 in [0, 1]
    height: Array  # (H, W) float32, m, fine relief (bump map); + = toward the pipe centre
    displacement: Array  # (H, W) float32, m, coarse geometry; + = toward the centre


# --------------------------------------------------------------------------- colour


def srgb_to_linear(c: Array | tuple[float, ...]) -> Array:
    """sRGB-encoded values in [0, 1] to linear."""
    c = np.asarray(c, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(c: Array) -> Array:
    """Linear values in [0, 1] to sRGB encoding."""
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055).astype(np.float32)


def rgb8(r: int, g: int, b: int) -> Array:
    """A linear colour from 8-bit sRGB, as one picks it from a photo."""
    return srgb_to_linear(np.array([r, g, b], dtype=np.float32) / 255.0)


def smoothstep(e0: float | Array, e1: float | Array, x: Array) -> Array:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return (t * t * (3.0 - 2.0 * t)).astype(np.float32)


def lerp(a: float, b: float, t: float) -> float:
    return a + (b - a) * t


def mix(a: Array, b: Array, t: Array) -> Array:
    """Blend channel-first colours (3, h, w) toward ``b`` ((3,) or (3, h, w)) by weights (h, w)."""
    return a + (as_colour(b) - a) * t


def as_colour(c: Array | tuple[float, ...]) -> Array:
    """A colour (3,) as (3, 1, 1) to broadcast over channel-first maps; maps pass through."""
    c = np.asarray(c, np.float32)
    return c.reshape(3, 1, 1) if c.ndim == 1 else c


# --------------------------------------------------------------------------- seeds


def sub_seed(seed: int, *names: object) -> int:
    """A 31-bit seed from a seed and names; stable across runs, unlike ``hash()``."""
    key = "/".join(str(n) for n in (seed, *names)).encode()
    return int.from_bytes(hashlib.blake2b(key, digest_size=4).digest(), "little") & 0x7FFFFFFF


def hash_uniform(seed: int, *keys: Array) -> Array:
    """Uniform [0, 1) values hashed from integer keys (splitmix64), same shape as the keys."""
    h = _splitmix(np.full(np.broadcast(*keys).shape, seed & 0xFFFFFFFFFFFFFFFF, np.uint64))
    for k in keys:
        h = _splitmix(h ^ np.asarray(k, dtype=np.int64).astype(np.uint64))
    return ((h >> np.uint64(11)).astype(np.float64) * 2.0**-53).astype(np.float32)


def _splitmix(x: Array) -> Array:
    z = x + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _noise(seed: int, wavelength: float, cellular: str = "") -> fnl.FastNoiseLite:
    """A FastNoise Lite generator for points given in metres (frequency = 1/wavelength).

    Perlin, or cellular with the given return type. Points are metres, not pre-scaled:
    float32 keeps ~1e-7 relative precision, ample for 0.1 mm detail metres away.
    """
    n = fnl.FastNoiseLite(seed)
    n.frequency = 1.0 / wavelength
    n.fractal_type = fnl.FractalType.FractalType_None
    if cellular:
        n.noise_type = fnl.NoiseType.NoiseType_Cellular
        n.cellular_distance_function = (
            fnl.CellularDistanceFunction.CellularDistanceFunction_Euclidean
        )
        n.cellular_return_type = getattr(fnl.CellularReturnType, f"CellularReturnType_{cellular}")
    else:
        n.noise_type = fnl.NoiseType.NoiseType_Perlin
    return n


@cache
def _noise_quantiles() -> Array:
    """Quantiles (0..1 in 1000 steps) of one octave of noise, to threshold it by coverage."""
    rng = np.random.default_rng(12345)
    pts = (rng.random((3, 200_000)) * 1000.0).astype(np.float32)
    return np.quantile(_noise(1, 1.0).gen_from_coords(pts), np.linspace(0, 1, 1001)).astype(
        np.float32
    )


def noise_threshold(coverage: float | Array) -> float | Array:
    """Noise level above which a fraction ``coverage`` of one octave (``Patch.noise``) lies."""
    levels = np.linspace(0, 1, 1001)
    out = np.interp(1.0 - np.clip(coverage, 0.0, 1.0), levels, _noise_quantiles())
    return out.astype(np.float32) if isinstance(out, np.ndarray) else float(out)


# --------------------------------------------------------------------------- patches


def _axes(wavelength: float, stretch: float) -> tuple[float, float]:
    """(λ around, λ along s) of a grain ``wavelength`` across, stretched by ``stretch``."""
    if stretch >= 1.0:
        return wavelength, wavelength * stretch
    return wavelength / stretch, wavelength


def _catmull_rom(values: Array, pos: Array, axis: int) -> Array:
    """Interpolate lattice ``values`` at fractional lattice positions ``pos`` along ``axis``."""
    i = np.floor(pos).astype(np.int64)
    t = (pos - i).astype(np.float32)
    t2, t3 = t * t, t * t * t
    weights = (
        0.5 * (-t3 + 2 * t2 - t),
        0.5 * (3 * t3 - 5 * t2 + 2),
        0.5 * (-3 * t3 + 4 * t2 + t),
        0.5 * (t3 - t2),
    )
    out = None
    for q, w in enumerate(weights):
        taken = np.take(values, i - 1 + q, axis=axis)
        term = taken * (w[:, None] if axis == 0 else w[None, :])
        out = term if out is None else out + term
    return out


@dataclass
class Patch:
    """A block of atlas texels (rows r0..r1, some columns) with their physical coordinates.

    ``frac`` is unwrapped: a patch straddling the seam has fractions running past 1 (or
    below 0), so distances inside it need no wrap handling; ``cols`` are the wrapped
    column indices in the atlas.
    """

    grid: AtlasGrid
    r0: int
    r1: int
    cols: Array  # (w,) int64 atlas columns
    frac: Array  # (w,) float64 perimeter fraction of each column, unwrapped
    s: Array  # (h,) float64 s of each row
    perim: Array  # (h,) float64 perimeter of each row

    @classmethod
    def rows(cls, grid: AtlasGrid, r0: int, r1: int) -> Patch:
        """All columns of rows r0..r1."""
        return cls(
            grid,
            r0,
            r1,
            np.arange(grid.width_px),
            grid.col_fraction().astype(np.float64),
            grid.row_s()[r0:r1].astype(np.float64),
            np.asarray(grid.row_perimeter, dtype=np.float64)[r0:r1],
        )

    @classmethod
    def around(
        cls, grid: AtlasGrid, s0: float, f0: float, half_s: float, half_a: float
    ) -> Patch | None:
        """Texels within ±half_s along s and ±half_a (m) of arc around (s0, fraction f0).

        None where that box misses the atlas rows. Columns are capped at one turn.
        """
        r0 = max(0, math.floor((s0 - half_s - grid.s_start) * grid.px_per_m))
        r1 = min(grid.height_px, math.ceil((s0 + half_s - grid.s_start) * grid.px_per_m) + 1)
        if r1 <= r0:
            return None
        return cls.window(grid, r0, r1, f0, half_a)

    @classmethod
    def window(cls, grid: AtlasGrid, r0: int, r1: int, f0: float, half_a: float) -> Patch:
        """Rows r0..r1 and the columns within ±half_a (m) of arc of fraction f0."""
        perim = np.asarray(grid.row_perimeter, dtype=np.float64)[r0:r1]
        w = grid.width_px
        half_cols = math.ceil(half_a / max(float(perim.min()), 1e-12) * w) + 1
        n = min(w, 2 * half_cols + 1)
        idx = math.floor(f0 * w) - n // 2 + np.arange(n)
        return cls(
            grid,
            r0,
            r1,
            np.mod(idx, w),
            (idx + 0.5) / w,
            grid.row_s()[r0:r1].astype(np.float64),
            perim,
        )

    @property
    def shape(self) -> tuple[int, int]:
        return (self.r1 - self.r0, len(self.cols))

    @property
    def texel_s(self) -> float:
        return 1.0 / self.grid.px_per_m

    @property
    def texel_a(self) -> float:
        return self.grid.perimeter_m / self.grid.width_px

    @property
    def texel(self) -> float:
        return max(self.texel_s, self.texel_a)

    def offsets(self, s0: float, f0: float) -> tuple[Array, Array]:
        """(Δs (h, 1), Δarc (h, w)) in metres from the point (s0, fraction f0)."""
        du = (self.s - s0)[:, None]
        dv = (self.frac[None, :] - f0) * self.perim[:, None]
        return du.astype(np.float32), dv.astype(np.float32)

    def _columns(self) -> slice | Array:
        c = self.cols
        if len(c) and c[-1] - c[0] == len(c) - 1 and np.all(np.diff(c) == 1):
            return slice(int(c[0]), int(c[-1]) + 1)
        return c

    def get(self, arr: Array) -> Array:
        return arr[self.r0 : self.r1, self._columns()]

    def put(self, arr: Array, values: Array) -> None:
        arr[self.r0 : self.r1, self._columns()] = values

    # ------------------------------------------------------------------ noise

    def _radius(self, s: Array) -> Array:
        g = self.grid
        perim = np.interp(s, g.row_s(), np.asarray(g.row_perimeter, dtype=np.float64))
        return perim / (2 * math.pi)

    def _lattice(
        self, level: int, along: bool, lo: float, hi: float
    ) -> tuple[Array, tuple[float, int] | None]:
        """Lattice points along one axis covering [lo, hi], with (1/step, first index).

        Level 0 samples the texels themselves. Lattices are aligned to s = 0 and to an
        integer count around the wall, so row chunks see the same lattice (no seams).
        """
        if level == 0:
            return (self.s if along else self.frac), None
        if along:
            inv_step = 1.0 / (self.texel_s * 2**level)
        else:
            inv_step = float(max(8, round(self.grid.width_px / 2**level)))
        # Catmull-Rom reads one point before and two after the cell it interpolates in;
        # one more each side absorbs rounding of positions that fall on lattice points.
        k0 = math.floor(lo * inv_step) - 2
        k1 = math.floor(hi * inv_step) + 4
        return np.arange(k0, k1) / inv_step, (inv_step, k0)

    def _evaluate(self, octaves: list[_Octave], s: Array, frac: Array, field: _Field) -> Array:
        """Sum of octaves at the points (s rows × fraction columns)."""
        radius = self._radius(s)
        phi = 2 * math.pi * frac[None, :]
        if field.twist:
            phi = phi + (field.twist * s / radius)[:, None]
        # Angles in float64 (s and fractions need it), products in float32 (half the work).
        cos_p, sin_p = np.cos(phi).astype(np.float32), np.sin(phi).astype(np.float32)
        r32 = radius.astype(np.float32)[:, None]
        coords = np.empty((3, len(s), len(frac)), dtype=np.float32)
        np.multiply(r32, cos_p, out=coords[0])
        np.multiply(r32, sin_p, out=coords[1])
        coords[0] += np.float32(field.offset[0])
        coords[1] += np.float32(field.offset[1])
        coords[2] = (s / field.ratio + field.offset[2]).astype(np.float32)[:, None]
        flat = coords.reshape(3, -1)
        total = np.zeros((len(s), len(frac)), dtype=np.float32)
        for octave in octaves:
            total += np.float32(octave.weight) * octave.noise.gen_from_coords(flat).reshape(
                total.shape
            )
        return total

    def _level(self, wavelength: float, texel: float, samples: float) -> int:
        return max(0, math.floor(math.log2(max(wavelength / (samples * texel), 1.0))))

    def _render(self, octaves: list[_Octave], field: _Field, samples: float) -> Array:
        """Evaluate octaves (coarse to fine), each on the coarsest lattice that resolves it.

        Coarse sums are carried down onto each finer lattice, so only the last step
        interpolates at full resolution.
        """
        groups: dict[tuple[int, int], list[_Octave]] = {}
        for octave in octaves:
            lam_a = octave.wavelength
            key = (
                self._level(lam_a * field.ratio, self.texel_s, samples),
                self._level(lam_a, self.texel_a, samples),
            )
            groups.setdefault(key, []).append(octave)
        # Lattices from fine to coarse: each must cover the points of the next finer one.
        keys = list(groups)
        lattices = []
        s_lo, s_hi, f_lo, f_hi = self.s.min(), self.s.max(), self.frac.min(), self.frac.max()
        for ls, la in reversed(keys):
            s_lat = self._lattice(ls, True, s_lo, s_hi)
            f_lat = self._lattice(la, False, f_lo, f_hi)
            lattices.append((s_lat, f_lat))
            s_lo, s_hi, f_lo, f_hi = s_lat[0][0], s_lat[0][-1], f_lat[0][0], f_lat[0][-1]
        acc: Array | None = None
        lat_s = lat_f = None
        for key, ((s_pts, new_s), (f_pts, new_f)) in zip(keys, reversed(lattices), strict=True):
            vals = self._evaluate(groups[key], s_pts, f_pts, field)
            if acc is not None:
                vals += _resample(acc, lat_s, lat_f, s_pts, f_pts)
            acc, lat_s, lat_f = vals, new_s, new_f
        if acc is None:
            return np.zeros(self.shape, dtype=np.float32)
        return _resample(acc, lat_s, lat_f, self.s, self.frac)

    def fade(self, lam_a: float, lam_s: float) -> float:
        """Weight of an octave: 1 when well resolved, 0 below two texels (no aliasing)."""
        ratio = min(lam_a / self.texel_a, lam_s / self.texel_s)
        return float(smoothstep(2.0, 4.0, np.float32(ratio)))

    def fbm(
        self,
        seed: int,
        wavelength: float,
        finest: float = 0.0,
        gain: float = 0.5,
        stretch: float = 1.0,
        twist: float = 0.0,
    ) -> Array:
        """Fractal noise, about unit standard deviation over its full band, float32 (h, w).

        ``wavelength`` (m) is the largest across the grain, halved each octave down to
        ``finest`` or the band limit. ``stretch`` lengthens the grain: > 1 makes streaks
        along s (wavelengths along s × stretch), < 1 streaks around the wall (wavelengths
        around ÷ stretch); ``twist`` = tan of the angle streaks along s lean by (helices).
        The normalisation does not depend on how many octaves the resolution keeps.
        """
        field = _Field.make(seed, stretch, twist)
        norm = _PERLIN_STD * math.sqrt(1.0 / (1.0 - gain * gain))
        octaves = []
        lam, amp = wavelength, 1.0 / norm
        for k in range(40):
            if lam < max(finest, 1e-9):
                break
            lam_a, lam_s = _axes(lam, stretch)
            fade = self.fade(lam_a, lam_s)
            if fade <= 0.0:
                break
            octaves.append(_Octave(_noise(sub_seed(seed, k), lam_a), amp * fade, lam_a))
            lam, amp = lam / 2.0, amp * gain
        return self._render(octaves, field, _SAMPLES_PER_WAVELENGTH)

    def noise(
        self, seed: int, wavelength: float, stretch: float = 1.0, twist: float = 0.0
    ) -> Array:
        """One octave of Perlin noise in about [-1, 1], faded to 0 where unresolved."""
        lam_a, lam_s = _axes(wavelength, stretch)
        fade = self.fade(lam_a, lam_s)
        if fade <= 0.0:
            return np.zeros(self.shape, dtype=np.float32)
        octave = _Octave(_noise(sub_seed(seed, 0), lam_a), fade, lam_a)
        return self._render([octave], _Field.make(seed, stretch, twist), _SAMPLES_PER_WAVELENGTH)

    def spots(self, seed: int, wavelength: float, coverage: float, clump: float = 0.0) -> Array:
        """Soft-edged blobs about wavelength/3 across covering ``coverage`` of the wall, [0, 1].

        ``clump`` (0..1) gathers them into clusters about ten wavelengths apart, as specks,
        pores and freckles of rust are in real walls. Unresolved spots fade toward their
        mean coverage rather than aliasing.
        """
        if coverage <= 0.0:
            return np.zeros(self.shape, dtype=np.float32)
        n = self.noise(seed, wavelength)
        fade = self.fade(wavelength, wavelength)
        if clump > 0.0:
            # Lognormal local coverage with mean ``coverage``: clusters, same total.
            a = 1.5 * clump
            cluster = self.fbm(sub_seed(seed, "clump"), 10 * wavelength, finest=3 * wavelength)
            local = coverage * np.exp(a * cluster - a * a / 2)
            threshold = noise_threshold(local)
        else:
            threshold = noise_threshold(coverage)
        # An edge about a texel wide: the noise changes by ~2/λ per metre.
        soft = 0.9 * self.texel / wavelength + 0.02
        # One-sided, so a wall asking for almost no spots gets none at all.
        sharp = smoothstep(threshold, threshold + 2 * soft, n)
        return (fade * sharp + (1.0 - fade) * coverage).astype(np.float32)

    def cells(self, seed: int, size: float, kind: str = "Distance", jitter: float = 1.0) -> Array:
        """Voronoi distance (cell units) of 3D cells about ``size`` apart: F1 or F2 - F1.

        ``kind`` is "Distance" (F1, ~0 at the cell's point), "Distance2Sub" (F2 - F1, 0 on
        cell borders) or "CellValue" (each cell's value in [-1, 1], + 1). Sampled on a lattice
        and interpolated: exact for the distances, blurred only near borders for values.
        """
        n = _noise(sub_seed(seed, "cells"), size, cellular=kind)
        n.cellular_jitter = jitter
        vals = self._render([_Octave(n, 1.0, size)], _Field.make(seed, 1.0, 0.0), _CELL_SAMPLES)
        return vals + np.float32(1.0)  # FastNoise Lite returns distance - 1


@dataclass(frozen=True)
class _Octave:
    noise: fnl.FastNoiseLite
    weight: float
    wavelength: float  # around the wall; along s it is wavelength × the field's ratio


@dataclass(frozen=True)
class _Field:
    """How a noise field maps the wall into noise space: offset, stretch and twist."""

    offset: Array  # (3,) m, decorrelates fields and keeps points off the noise lattice
    ratio: float  # wavelength along s / wavelength around
    twist: float

    @classmethod
    def make(cls, seed: int, stretch: float, twist: float) -> _Field:
        lam_a, lam_s = _axes(1.0, stretch)
        offset = np.random.default_rng(seed).random(3) * 0.5 + 0.1
        return cls(offset, lam_s / lam_a, twist)


def _resample(
    vals: Array,
    lat_s: tuple[float, int] | None,
    lat_f: tuple[float, int] | None,
    s_pts: Array,
    f_pts: Array,
) -> Array:
    """Interpolate lattice values onto (s rows × fraction columns); None axes pass through."""
    if lat_f is not None:
        vals = _catmull_rom(vals, f_pts * lat_f[0] - lat_f[1], axis=1)
    if lat_s is not None:
        vals = _catmull_rom(vals, s_pts * lat_s[0] - lat_s[1], axis=0)
    return vals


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


def _brick_faces(p: Patch, bond: _Bond, rich: float, colour: Array | None, seed: int) -> Array:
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

    face = _brick_faces(p, bond, rich, colour, seed)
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


MATERIALS: dict[str, MaterialFn] = {
    "brick": _brick,
    "pvc": _pvc,
    "cement": _cement,
    "copper": _copper,
    "stainless": _stainless,
    "corroded_steel": _corroded_steel,
}


# --------------------------------------------------------------------------- joints


def _joints(p: Patch, surf: Surface, spacing: float) -> None:
    """Pipe joints: a dark seam with a small groove around the wall every ``spacing``."""
    s = p.s[:, None]
    k = np.rint(s / spacing)
    d = np.where(k >= 1, np.abs(s - k * spacing), np.inf)
    # The gap scales with the pipe: hairline on small copper, a few mm on sewers.
    gap = float(np.clip(p.grid.perimeter_m / 150.0, 0.0005, 0.004))
    t = p.texel_s
    seam = np.broadcast_to(smoothstep(gap / 2 + t / 2, gap / 2 - t / 2, d), p.shape)
    surf.shade(np.broadcast_to(1.0 - 0.15 * smoothstep(4 * gap, gap, d), p.shape))
    surf.coat(seam, np.array([0.02, 0.018, 0.016], np.float32), 0.9, 0.0)
    surf.height -= (seam * min(0.001, gap / 2)).astype(np.float32)


# --------------------------------------------------------------------------- entry


def make_wall_maps(wall: Wall, grid: AtlasGrid, seed: int) -> WallMaps:
    """Base material maps of the whole atlas grid for ``wall`` (no scene features)."""
    h, w = grid.height_px, grid.width_px
    maps = WallMaps(
        albedo=np.empty((h, w, 3), np.float32),
        roughness=np.empty((h, w), np.float32),
        metallic=np.empty((h, w), np.float32),
        height=np.empty((h, w), np.float32),
        displacement=np.zeros((h, w), np.float32),
    )
    build = MATERIALS[wall.material]
    rich = float(np.clip(wall.richness_value(), 0.0, 1.0))
    colour = None if wall.colour is None else np.asarray(wall.colour, np.float32)
    mat_seed = sub_seed(seed, wall.material)
    step = max(1, _CHUNK_TEXELS // max(w, 1))
    log.debug("wall %s: %d x %d texels in chunks of %d rows", wall.material, h, w, step)
    for r0 in range(0, h, step):
        p = Patch.rows(grid, r0, min(h, r0 + step))
        surf = build(p, rich, colour, mat_seed)
        if wall.joint_spacing is not None:
            _joints(p, surf, wall.joint_spacing)
        maps.albedo[p.r0 : p.r1] = np.moveaxis(np.clip(surf.albedo, 0.0, 1.0), 0, -1)
        maps.roughness[p.r0 : p.r1] = np.clip(surf.roughness, 0.0, 1.0)
        maps.metallic[p.r0 : p.r1] = np.clip(surf.metallic, 0.0, 1.0)
        maps.height[p.r0 : p.r1] = surf.height
    return maps
