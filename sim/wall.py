"""The wall's base maps: a spec's material recipe run over the atlas, plus pipe joints.

The atlas is built in row chunks to bound memory; the noise engine's lattices are fixed
on the wall, so the chunks join without seams. Scene features (defects, deposits, leaves)
are painted over these maps afterwards by `sim.paint`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .atlas import AtlasGrid
from .colour import smoothstep
from .materials import MATERIALS, Surface
from .noise import Patch
from .seeding import sub_seed
from .spec import Wall

log = logging.getLogger(__name__)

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
    # (H, W) float32 in [0, 1]: how much of each texel a hole or slot takes (None: none).
    # Only the truth atlas is darkened by it: the mesh already carries the opening, and a
    # black texel beside the outline, filtered by the renderer, would shade the wall next
    # to the edge (stainless-80mm's rims showed the laser stripe fading a line or two early).
    opening: Array | None = None

    @classmethod
    def blank(cls, h: int, w: int) -> WallMaps:
        """Maps of h × w texels, all zero, for a painter to fill."""
        return cls(
            albedo=np.zeros((h, w, 3), np.float32),
            roughness=np.zeros((h, w), np.float32),
            metallic=np.zeros((h, w), np.float32),
            height=np.zeros((h, w), np.float32),
            displacement=np.zeros((h, w), np.float32),
        )


def atlas_albedo(maps: WallMaps) -> Array:
    """The wall's albedo as the truth atlas records it: black where it is cut away."""
    if maps.opening is None:
        return maps.albedo
    return maps.albedo * (1.0 - maps.opening)[..., None]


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


def make_wall_maps(wall: Wall, grid: AtlasGrid, seed: int) -> WallMaps:
    """Base material maps of the whole atlas grid for ``wall`` (no scene features)."""
    h, w = grid.height_px, grid.width_px
    maps = WallMaps.blank(h, w)
    recipe = MATERIALS[wall.material].recipe
    rich = float(np.clip(wall.richness_value(), 0.0, 1.0))
    colour = None if wall.colour is None else np.asarray(wall.colour, np.float32)
    mat_seed = sub_seed(seed, wall.material)
    step = max(1, _CHUNK_TEXELS // max(w, 1))
    log.debug("wall %s: %d x %d texels in chunks of %d rows", wall.material, h, w, step)
    for r0 in range(0, h, step):
        p = Patch.rows(grid, r0, min(h, r0 + step))
        surf = recipe(p, rich, colour, mat_seed)
        if wall.joint_spacing is not None:
            _joints(p, surf, wall.joint_spacing)
        maps.albedo[p.r0 : p.r1] = np.moveaxis(np.clip(surf.albedo, 0.0, 1.0), 0, -1)
        maps.roughness[p.r0 : p.r1] = np.clip(surf.roughness, 0.0, 1.0)
        maps.metallic[p.r0 : p.r1] = np.clip(surf.metallic, 0.0, 1.0)
        maps.height[p.r0 : p.r1] = surf.height
    return maps
