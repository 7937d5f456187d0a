"""What a camera sees of standing water: its colour, the silt clouding it, and what floats.

Drain water is not a clean mirror: a film of fat and silt, foam, bits of leaf and twig
and whole leaves float on it, and in turbid water slow clouds of silt show through the
surface. A camera looking down at it sees those; a uniform colour (what the water was
before) left the lower half of every 360° frame of `pvc-drain`'s water stretch blank,
and the peer SfM split there.

The water surface gets maps like the wall's over its own grid: rows along s from the
water's start, columns across it from one water line (u = 0, x < 0) to the other. The
surface is flat (height and displacement carry only the leaves' relief, as a bump).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .atlas import AtlasGrid
from .centreline import Centreline
from .colour import rgb8, smoothstep
from .noise import Patch, noise_threshold
from .paint import leaf_layout, paint_leaf, section_point, under_water
from .seeding import sub_seed
from .spec import Spec, Water
from .wall import WallMaps

log = logging.getLogger(__name__)

Array = np.ndarray

WATER_COLOUR_CLEAR = np.array([0.02, 0.025, 0.02], np.float32)
WATER_COLOUR_MUDDY = np.array([0.16, 0.12, 0.07], np.float32)
WATER_ROUGHNESS = 0.04  # still water: a sharp highlight of the probe's lamp
# What floats, each with its colour and roughness. The film is fat, soap and silt drawn
# into streaks by the flow; foam is clusters of bubbles a millimetre or so across; the
# debris is bits of leaf, twig and grit.
FILM_COLOUR = rgb8(120, 108, 88)
FOAM_COLOUR = rgb8(200, 196, 184)
DEBRIS_COLOUR = rgb8(40, 28, 18)
MAX_TEXELS = 16_000_000  # the water's maps never outgrow a wall atlas (budget.py)
_CHUNK_TEXELS = 1 << 20


def water_extent(spec: Spec, cl: Centreline) -> tuple[float, float]:
    """The water's s range along the pipe."""
    w = spec.water
    return w.s_start, cl.length if w.s_end is None else min(w.s_end, cl.length)


def water_widths(spec: Spec, cl: Centreline, s: Array) -> Array:
    """Width of the water surface at s: the chord at its depth (round) or the box's width."""
    size = cl.size(s)
    if spec.pipe.section != "round":
        return size[:, 0]
    y = -size[:, 1] / 2 + spec.water.depth
    return 2 * np.sqrt(np.maximum((size[:, 0] / 2) ** 2 - y**2, 0.0))


def water_grid(spec: Spec, cl: Centreline) -> AtlasGrid:
    """Texel grid of the water surface at the wall's atlas resolution (capped)."""
    s0, s1 = water_extent(spec, cl)
    length = max(s1 - s0, 1e-6)
    widest = float(water_widths(spec, cl, np.linspace(s0, s1, 257)).max())
    px = spec.wall.atlas_resolution
    px = min(px, math.sqrt(MAX_TEXELS / max(length * widest, 1e-12)))
    height = max(1, int(round(length * px)))
    width = max(8, int(round(widest * px)))
    px_per_m = height / length
    row_s = s0 + (np.arange(height) + 0.5) / px_per_m
    return AtlasGrid(px_per_m, s0, height, width, widest, water_widths(spec, cl, row_s), "box")


def _surface(p: Patch, water: Water, seed: int) -> tuple[Array, Array]:
    """Albedo (h, w, 3) and roughness (h, w) of one block of rows, before the leaves."""
    t, amount = water.turbidity, water.floating
    base = (1 - t) * WATER_COLOUR_CLEAR + t * WATER_COLOUR_MUDDY
    # Silt clouds: only turbid water has them to show.
    clouds = 1.0 + 0.3 * t * p.fbm(sub_seed(seed, "silt"), 0.12, finest=0.004)
    albedo = base[None, None, :] * np.clip(clouds, 0.4, 1.6)[..., None]
    rough = np.full(p.shape, WATER_ROUGHNESS, np.float32)
    foam = p.spots(sub_seed(seed, "foam"), 0.004, 0.06 * amount, clump=0.8)
    debris = p.spots(sub_seed(seed, "debris"), 0.008, 0.04 * amount, clump=0.5)
    layers = {
        # Film: streaks along the flow, thinning at their edges.
        "film": (_film(p, sub_seed(seed, "film"), 0.35 * amount), FILM_COLOUR, 0.3),
        "foam": (foam, FOAM_COLOUR, 0.6),
        "debris": (debris, DEBRIS_COLOUR, 0.7),
    }
    for name, (alpha, colour, roughness) in layers.items():
        tone = 1.0 + 0.2 * p.fbm(sub_seed(seed, "tone", name), 0.01, finest=0.001)
        albedo += (colour[None, None, :] * tone[..., None] - albedo) * alpha[..., None]
        rough += (roughness - rough) * alpha
    return albedo, rough


def _film(p: Patch, seed: int, coverage: float) -> Array:
    """Film over ``coverage`` of the surface, streaked 3:1 along s, patchy in thickness."""
    if coverage <= 0:
        return np.zeros(p.shape, np.float32)
    n = p.fbm(seed, 0.05, finest=0.0015, stretch=3.0)
    edge = noise_threshold(coverage)
    thick = 0.45 + 0.35 * p.fbm(sub_seed(seed, "thick"), 0.02, finest=0.001)
    return (smoothstep(edge, edge + 0.3, n) * np.clip(thick, 0.1, 0.9)).astype(np.float32)


def make_water_maps(
    spec: Spec, cl: Centreline, grid: AtlasGrid, seed: int, leaves_seed: int
) -> WallMaps:
    """Material maps of the water surface: colour, film, foam, debris and floating leaves
    (``leaves_seed``: the layout's seed, the wall painter's, which leaves these out)."""
    h, w = grid.height_px, grid.width_px
    maps = WallMaps.blank(h, w)
    step = max(1, _CHUNK_TEXELS // max(w, 1))
    for r0 in range(0, h, step):
        p = Patch.rows(grid, r0, min(h, r0 + step))
        albedo, rough = _surface(p, spec.water, seed)
        maps.albedo[p.r0 : p.r1] = np.clip(albedo, 0.0, 1.0)
        maps.roughness[p.r0 : p.r1] = np.clip(rough, 0.0, 1.0)
    _floating_leaves(maps, grid, spec, cl, leaves_seed)
    log.debug("water %d x %d texels (%.3g px/mm)", w, h, grid.px_per_m / 1e3)
    return maps


def _floating_leaves(
    maps: WallMaps, grid: AtlasGrid, spec: Spec, cl: Centreline, seed: int
) -> None:
    """The spec's leaves that fell where the water is, painted where they float on it."""
    if spec.leaves is None:
        return
    for leaf in leaf_layout(spec, spec.leaves, seed):
        if not under_water(spec, leaf.s, leaf.theta):
            continue
        x, _ = section_point(spec.pipe, leaf.s, leaf.theta)
        half = float(water_widths(spec, cl, np.array([leaf.s]))[0]) / 2
        u = (x + half) / max(2 * half, 1e-12)
        paint_leaf(maps, grid, leaf, float(np.clip(u, 0.0, 1.0)))
