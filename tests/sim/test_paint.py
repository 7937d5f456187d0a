"""Scene features painted onto the wall maps: openings, defects, deposits and leaves."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sim.atlas import AtlasGrid, box_fraction_of_theta
from sim.paint import paint_features, section_size_at
from sim.spec import Spec, parse_spec
from sim.wall import WallMaps, atlas_albedo

PX_PER_MM = 2
DIAMETER = 0.1
PERIMETER = math.pi * DIAMETER


def make_grid(length: float = 0.3, s_start: float = 0.0) -> AtlasGrid:
    ppm = PX_PER_MM * 1000
    h, w = round(length * ppm), round(PERIMETER * ppm)
    return AtlasGrid(ppm, s_start, h, w, PERIMETER, np.full(h, PERIMETER), "round")


def plain_maps(grid: AtlasGrid, metallic: float = 0.0) -> WallMaps:
    h, w = grid.height_px, grid.width_px
    return WallMaps(
        albedo=np.full((h, w, 3), 0.5, np.float32),
        roughness=np.full((h, w), 0.5, np.float32),
        metallic=np.full((h, w), metallic, np.float32),
        height=np.zeros((h, w), np.float32),
        displacement=np.zeros((h, w), np.float32),
    )


def make_spec(**parts) -> Spec:
    data = {
        "name": "paint-test",
        "pipe": {
            "section": "round",
            "diameter": f"{DIAMETER * 1000:g} mm",
            "segments": [{"type": "straight", "length": "1 m"}],
        },
        "wall": {"material": "cement", "atlas_resolution": f"{PX_PER_MM} px/mm"},
        "probe": {
            "camera": {
                "model": "PINHOLE",
                "width": 64,
                "height": 48,
                "fov": "90 deg",
                "frame_rate": "30 Hz",
            }
        },
        "motion": {"speed": "10 mm/s", "length": "10 mm"},
    }
    return parse_spec(data | parts)


def painted(spec: Spec, grid: AtlasGrid | None = None, seed: int = 1, metallic: float = 0.0):
    grid = grid or make_grid()
    maps = plain_maps(grid, metallic)
    paint_features(maps, grid, spec, seed)
    return maps, grid


def distance_map(grid: AtlasGrid, s0: float, theta0: float) -> np.ndarray:
    """Distance (m) on the unrolled wall from (s0, θ0) to every texel, wrapping around."""
    ds = grid.row_s()[:, None] - s0
    df = grid.col_fraction()[None, :] - theta0 / (2 * math.pi)
    df = (df + 0.5) % 1.0 - 0.5
    return np.hypot(ds, df * PERIMETER)


TEXEL = 1 / (PX_PER_MM * 1000)


def test_a_hole_is_black_in_the_atlas_and_leaves_the_rendered_material_alone():
    spec = make_spec(
        defects=[{"type": "hole", "s": "100 mm", "theta": "90 deg", "diameter": "20 mm"}]
    )
    maps, grid = painted(spec, metallic=1.0)
    r = distance_map(grid, 0.1, math.pi / 2)
    inside, outside = r < 0.01 - TEXEL, r > 0.01 + TEXEL
    atlas = atlas_albedo(maps)
    assert np.all(atlas[inside] == 0)
    assert np.all(atlas[outside] == 0.5)
    edge = ~inside & ~outside
    assert np.all((atlas[edge] >= 0) & (atlas[edge] <= 0.5)) and np.any(atlas[edge] % 0.5 != 0)
    # The mesh carries the opening; the maps the renderer filters keep the wall's
    # material up to the outline, so no dark texel shades the wall beside the rim.
    assert np.all(maps.albedo == 0.5) and np.all(maps.metallic == 1.0)
    assert np.all(maps.roughness == 0.5)
    assert not np.any(maps.displacement)


def test_a_slot_is_a_rotated_stadium():
    slot = {"type": "slot", "s": "100 mm", "theta": "180 deg", "length": "40 mm", "width": "8 mm"}
    along, _ = painted(make_spec(defects=[slot | {"orientation": "0 deg"}]))
    around, grid = painted(make_spec(defects=[slot | {"orientation": "90 deg"}]))
    s = grid.row_s()

    def lum(maps: WallMaps, ds: float, da: float) -> float:
        """Mean atlas albedo at Δs along and Δarc around from the slot's centre."""
        i = int(np.argmin(np.abs(s - (0.1 + ds))))
        j = round((math.pi + da / (DIAMETER / 2)) / (2 * math.pi) * grid.width_px - 0.5)
        return float(atlas_albedo(maps)[i, j].mean())

    assert lum(along, 0.015, 0) == 0 and lum(along, 0, 0.015) == 0.5
    assert lum(around, 0, 0.015) == 0 and lum(around, 0.015, 0) == 0.5
    # Round ends: the corner of the bounding box stays untouched.
    assert lum(along, 0.019, 0.0035) == 0.5


def test_a_dent_pushes_the_wall_in_smoothly_and_only_inside_its_radius():
    dent = {"type": "dent", "s": "150 mm", "theta": "45 deg", "diameter": "30 mm", "depth": "2 mm"}
    maps, grid = painted(make_spec(defects=[dent]))
    r = distance_map(grid, 0.15, math.pi / 4)
    d = maps.displacement
    assert d.max() == pytest.approx(0.002, rel=0.01)
    assert np.all(d[r >= 0.015] == 0)
    assert np.all(d[r < 0.014] > 0)
    ring = (r > 0.0075 - TEXEL) & (r < 0.0075 + TEXEL)
    assert d[ring].mean() == pytest.approx(0.001, rel=0.1)  # cos²(π/4) = ½ at half radius


def test_a_pit_is_a_dark_depression():
    pit = {"type": "pit", "s": "80 mm", "theta": "270 deg", "diameter": "8 mm", "depth": "1 mm"}
    maps, grid = painted(make_spec(defects=[pit]))
    r = distance_map(grid, 0.08, 1.5 * math.pi)
    assert maps.displacement.min() == pytest.approx(-0.001, rel=0.05)
    assert np.all(maps.displacement[r < 0.0035] < 0)
    assert np.all(maps.displacement[r > 0.0045] == 0)
    centre = maps.albedo[r < 0.001].mean()
    rim = maps.albedo[(r > 0.003) & (r < 0.0035)].mean()
    assert centre < rim < 0.5


def test_a_crack_is_a_dark_groove():
    crack = {
        "type": "crack",
        "s": "150 mm",
        "theta": "90 deg",
        "length": "60 mm",
        "width": "1.5 mm",
        "depth": "0.5 mm",
        "orientation": "90 deg",
    }
    maps, grid = painted(make_spec(defects=[crack]))
    dark = maps.albedo.mean(axis=2) < 0.1
    assert dark.sum() * TEXEL * TEXEL > 0.5 * 0.06 * 0.0015  # most of its length and width
    assert maps.height.min() == pytest.approx(-0.0005, rel=0.05)
    rows, cols = np.nonzero(dark)
    extent_around = (cols.max() - cols.min()) * PERIMETER / grid.width_px
    extent_along = (rows.max() - rows.min()) * TEXEL
    assert 0.04 < extent_around < 0.08 and extent_along < extent_around  # runs around


def test_corrosion_is_a_rough_rust_patch_with_material_loss():
    patch = {
        "type": "corrosion",
        "s": "150 mm",
        "theta": "0 deg",
        "size": "40 mm",
        "depth": "0.4 mm",
    }
    maps, grid = painted(make_spec(defects=[patch]), metallic=1.0)
    r = distance_map(grid, 0.15, 0.0)
    core = r < 0.01
    assert maps.metallic[core].max() < 0.05
    assert maps.roughness[core].mean() > 0.85
    rgb = maps.albedo[core].mean(axis=0)
    assert rgb[0] > rgb[1] > rgb[2]  # orange-brown
    assert -maps.displacement[core].mean() == pytest.approx(0.0004, rel=0.3)
    assert maps.displacement.max() == 0
    assert np.all(maps.albedo[r > 0.035] == 0.5)


def test_deposits_stick_out_within_their_band_thickest_in_the_middle():
    sediment = {
        "type": "sediment",
        "s_start": "50 mm",
        "s_end": "250 mm",
        "theta": "180 deg",
        "extent": "90 deg",
        "thickness": "5 mm",
    }
    maps, grid = painted(make_spec(deposits=[sediment]))
    d = maps.displacement
    s = grid.row_s()
    mid = np.abs(s - 0.15) < 0.01
    f = grid.col_fraction()
    bottom, top = np.abs(f - 0.5) < 0.02, np.abs(f - 0.5) > 0.25
    assert d.max() <= 0.005 + 1e-9
    assert d[np.ix_(mid, bottom)].mean() > 0.003
    assert np.all(d[:, top] == 0)
    assert np.all(d[s < 0.03] == 0) and np.all(d[s > 0.27] == 0)
    edge = np.abs(f - 0.5 - 0.1) < 0.01  # toward the side of the band
    assert d[np.ix_(mid, edge)].mean() < d[np.ix_(mid, bottom)].mean()
    assert maps.albedo[np.ix_(mid, bottom)].mean() != pytest.approx(0.5, abs=0.02)


@pytest.mark.parametrize("kind", ["sediment", "grease", "scale"])
def test_each_deposit_has_its_look(kind):
    dep = {
        "type": kind,
        "s_start": "50 mm",
        "s_end": "250 mm",
        "extent": "120 deg",
        "thickness": "2 mm",
    }
    maps, grid = painted(make_spec(deposits=[dep]))
    f = grid.col_fraction()
    mid = np.abs(grid.row_s() - 0.15) < 0.02
    core = mid[:, None] & (np.abs(f - 0.5) < 0.05)[None, :]
    lum = maps.albedo[core].mean()
    rough = maps.roughness[core].mean()
    if kind == "grease":
        assert lum < 0.1 and rough < 0.35  # dark and glossy
    elif kind == "scale":
        assert lum > 0.35 and rough > 0.8  # whitish crust (linear albedo)
    else:
        assert 0.1 < lum < 0.3 and rough > 0.85  # silty brown-grey


def test_a_full_ring_deposit_covers_every_column():
    dep = {
        "type": "scale",
        "s_start": "100 mm",
        "s_end": "200 mm",
        "extent": "360 deg",
        "thickness": "1 mm",
    }
    maps, grid = painted(make_spec(deposits=[dep]))
    i = int(np.argmin(np.abs(grid.row_s() - 0.15)))
    assert np.all(maps.displacement[i] > 0.0005)


def test_leaves_lie_on_the_bottom_in_about_the_asked_number():
    leaves = {
        "count": 8,
        "size": "12 mm",
        "s_start": "20 mm",
        "s_end": "280 mm",
        "spread": "90 deg",
    }
    maps, grid = painted(make_spec(leaves=leaves), seed=3)
    mask = (np.abs(maps.albedo - 0.5).max(axis=2) > 0.02).astype(np.uint8)
    n, _ = cv2.connectedComponents(mask)
    assert 5 <= n - 1 <= 8  # a few may overlap
    f = grid.col_fraction()
    cols = np.nonzero(mask.any(axis=0))[0]
    assert np.all(np.abs(f[cols] - 0.5) < 0.15)  # around the bottom, θ = π
    assert 0.0003 <= maps.displacement.max() <= 0.002
    assert maps.displacement.min() >= 0
    assert np.any(maps.height != 0)


def test_a_feature_across_the_seam_wraps_around():
    spec = make_spec(
        defects=[{"type": "hole", "s": "100 mm", "theta": "1 deg", "diameter": "20 mm"}]
    )
    maps, grid = painted(spec)
    atlas = atlas_albedo(maps)
    i = int(np.argmin(np.abs(grid.row_s() - 0.1)))
    row = atlas[i].mean(axis=1)
    assert row[0] == 0 and row[-1] == 0
    assert row[grid.width_px // 2] == 0.5
    r = distance_map(grid, 0.1, math.radians(1))
    assert np.all(atlas[r < 0.01 - TEXEL] == 0)


def test_box_sections_place_features_by_the_ray_from_the_centre():
    pipe = {
        "section": "box",
        "width": "120 mm",
        "height": "60 mm",
        "segments": [{"type": "straight", "length": "1 m"}],
    }
    spec = make_spec(
        pipe=pipe, defects=[{"type": "hole", "s": "100 mm", "theta": "60 deg", "diameter": "10 mm"}]
    )
    per = 0.36
    h, w = 600, 720
    grid = AtlasGrid(2000.0, 0.0, h, w, per, np.full(h, per), "box")
    maps, _ = painted(spec, grid)
    f0 = float(box_fraction_of_theta(math.radians(60), 0.12, 0.06))
    i = int(np.argmin(np.abs(grid.row_s() - 0.1)))
    j = int(f0 * w)
    assert atlas_albedo(maps)[i, j].max() == 0
    assert section_size_at(spec.pipe, 0.5) == pytest.approx((0.12, 0.06))


def test_section_size_follows_reducers():
    pipe = {
        "section": "round",
        "diameter": "100 mm",
        "segments": [
            {"type": "straight", "length": "100 mm"},
            {"type": "reducer", "length": "100 mm", "diameter": "60 mm"},
            {"type": "straight", "length": "100 mm"},
        ],
    }
    spec = make_spec(pipe=pipe)
    assert section_size_at(spec.pipe, 0.05) == pytest.approx((0.1, 0.1))
    assert section_size_at(spec.pipe, 0.15) == pytest.approx((0.08, 0.08))
    assert section_size_at(spec.pipe, 0.25) == pytest.approx((0.06, 0.06))


def test_features_outside_the_grid_are_skipped_and_straddling_ones_clipped():
    far = {"type": "hole", "s": "800 mm", "theta": "90 deg", "diameter": "20 mm"}
    edge = {"type": "hole", "s": "303 mm", "theta": "90 deg", "diameter": "20 mm"}
    maps, grid = painted(make_spec(defects=[far]))
    assert np.all(atlas_albedo(maps) == 0.5)
    maps, grid = painted(make_spec(defects=[edge]))
    j = round(0.25 * grid.width_px - 0.5)
    assert atlas_albedo(maps)[-1, j].max() == 0
    assert np.all(atlas_albedo(maps)[:-20] == 0.5)


def test_painting_is_deterministic_and_seeded():
    leaves = {"count": 6, "size": "20 mm", "s_start": "20 mm", "s_end": "280 mm"}
    crack = {"type": "crack", "s": "150 mm", "theta": "90 deg", "length": "50 mm", "width": "1 mm"}
    spec = make_spec(leaves=leaves, defects=[crack])
    a, _ = painted(spec, seed=5)
    b, _ = painted(spec, seed=5)
    c, _ = painted(spec, seed=6)
    for name in ("albedo", "roughness", "metallic", "height", "displacement"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.albedo, c.albedo)
