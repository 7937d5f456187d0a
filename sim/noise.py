"""The noise engine of the wall materials: band-limited, seamless noise in physical units.

Every field is a function of the physical position on the wall, (s, arc position), so the
same wall at 5 or 20 px/mm shows the same features: the atlas resolution only decides
which of the finest details are resolved (octaves finer than about two texels are
dropped, so nothing aliases). Noise is sampled in 3D on the cylinder
(R cos φ, R sin φ, s) with R = perimeter / 2π, which makes every field seamless around
the pipe.

Coarse octaves are sampled on a coarser lattice of the same (s, fraction) grid and
interpolated (Catmull-Rom), so a many-octave field costs about two full-resolution noise
evaluations instead of one per octave. Lattices are aligned to s = 0 and to an integer
count around the wall, so a wall built in row chunks has no seams between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import pyfastnoiselite.pyfastnoiselite as fnl

from .atlas import AtlasGrid
from .colour import smoothstep
from .seeding import generator, sub_seed

# Octaves are placed on a lattice with at least this many samples per wavelength; Voronoi
# distances have kinks, so they get more.
_SAMPLES_PER_WAVELENGTH = 4.0
_CELL_SAMPLES = 8.0
# Standard deviation of one octave of 3D Perlin noise from FastNoise Lite. Perlin costs half
# as much as OpenSimplex2 here, and the octaves' random offsets hide its lattice.
_PERLIN_STD = 0.26

Array = np.ndarray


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

    def noise(self, seed: int, wavelength: float) -> Array:
        """One octave of Perlin noise in about [-1, 1], faded to 0 where unresolved."""
        fade = self.fade(wavelength, wavelength)
        if fade <= 0.0:
            return np.zeros(self.shape, dtype=np.float32)
        octave = _Octave(_noise(sub_seed(seed, 0), wavelength), fade, wavelength)
        return self._render([octave], _Field.make(seed, 1.0, 0.0), _SAMPLES_PER_WAVELENGTH)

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

    def cells(self, seed: int, size: float, kind: str = "Distance") -> Array:
        """Voronoi distance (cell units) of 3D cells about ``size`` apart: F1 or F2 - F1.

        ``kind`` is "Distance" (F1, ~0 at the cell's point), "Distance2Sub" (F2 - F1, 0 on
        cell borders) or "CellValue" (each cell's value in [-1, 1], + 1). Sampled on a lattice
        and interpolated: exact for the distances, blurred only near borders for values.
        """
        n = _noise(sub_seed(seed, "cells"), size, cellular=kind)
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
        offset = generator(seed).random(3) * 0.5 + 0.1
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
