"""Procedural wall materials: deterministic, seamless, physical in scale, graded by richness."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sim.atlas import AtlasGrid
from sim.colour import linear_to_srgb
from sim.materials import MATERIALS
from sim.spec import SpecError, Wall, parse_spec
from sim.wall import WallMaps, make_wall_maps

MATERIAL_NAMES = sorted(MATERIALS)


def make_grid(perimeter: float, length: float, px_per_mm: float, s_start: float = 0.0) -> AtlasGrid:
    ppm = px_per_mm * 1000
    w, h = round(perimeter * ppm), round(length * ppm)
    return AtlasGrid(ppm, s_start, h, w, perimeter, np.full(h, perimeter), "round")


def make_wall(material: str, richness: str | float = "medium", px_per_mm: float = 2, **kw) -> Wall:
    data = {"material": material, "richness": richness, "atlas_resolution": f"{px_per_mm} px/mm"}
    return Wall.model_validate(data | kw)


def luminance(maps: WallMaps) -> np.ndarray:
    """sRGB-encoded luma in [0, 1], as a camera image of the albedo would hold it."""
    return linear_to_srgb(maps.albedo) @ np.array([0.299, 0.587, 0.114], np.float32)


SMALL = make_grid(0.1, 0.06, 2)  # 200 x 120 texels


@pytest.mark.parametrize("material", MATERIAL_NAMES)
def test_same_seed_same_maps_other_seed_other_wall(material):
    wall = make_wall(material, "rich")
    a, b, c = (make_wall_maps(wall, SMALL, seed) for seed in (3, 3, 4))
    for name in ("albedo", "roughness", "metallic", "height", "displacement"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.abs(a.albedo - c.albedo).mean() > 0.005
    assert np.abs(a.height - c.height).mean() > 0


@pytest.mark.parametrize("material", MATERIAL_NAMES)
def test_maps_have_the_promised_shapes_types_and_ranges(material):
    maps = make_wall_maps(make_wall(material, "rich"), SMALL, 1)
    h, w = SMALL.height_px, SMALL.width_px
    assert maps.albedo.shape == (h, w, 3)
    for name in ("roughness", "metallic", "height", "displacement"):
        assert getattr(maps, name).shape == (h, w), name
    for name in ("albedo", "roughness", "metallic", "height", "displacement"):
        arr = getattr(maps, name)
        assert arr.dtype == np.float32, name
        assert np.all(np.isfinite(arr)), name
    for name in ("albedo", "roughness", "metallic"):
        arr = getattr(maps, name)
        assert arr.min() >= 0.0 and arr.max() <= 1.0, name
    assert np.abs(maps.height).max() < 0.01  # fine relief: millimetres at most
    assert np.abs(maps.height).max() > 0
    assert not np.any(maps.displacement)  # base materials displace nothing


def test_metals_are_metallic_and_masonry_is_not():
    metal = {m: make_wall_maps(make_wall(m, "poor"), SMALL, 2).metallic.mean() for m in MATERIALS}
    # Copper in service carries a partly diffuse tarnish film; stainless stays bare.
    assert metal["copper"] > 0.75 and metal["stainless"] > 0.9
    assert metal["brick"] == 0 and metal["pvc"] == 0 and metal["cement"] == 0
    assert metal["corroded_steel"] < 0.3  # mostly covered by rust
    rough = {m: make_wall_maps(make_wall(m, "poor"), SMALL, 2).roughness.mean() for m in MATERIALS}
    assert rough["brick"] > 0.8 and rough["cement"] > 0.8
    assert rough["pvc"] < 0.45 and 0.2 < rough["stainless"] < 0.45


def seam_rank(field: np.ndarray) -> float:
    """Where the seam's step (column W-1 to 0) ranks among all neighbour steps, 0..1."""
    steps = np.abs(np.diff(field, axis=1)).mean(axis=0)
    seam = np.abs(field[:, 0] - field[:, -1]).mean()
    return float((steps < seam).mean())


@pytest.mark.parametrize("material", MATERIAL_NAMES)
def test_wall_is_seamless_around_the_pipe(material):
    grid = make_grid(0.12, 0.2, 3)
    maps = make_wall_maps(make_wall(material, "rich", 3), grid, 5)
    # The step across the seam is like any other step between neighbouring columns.
    assert seam_rank(luminance(maps)) < 0.98
    assert seam_rank(maps.height) < 0.98


def test_row_chunks_and_grid_origin_do_not_change_the_wall():
    # A grid starting 30 mm later sees the same wall at the same s.
    full = make_grid(0.1, 0.3, 2)
    late = make_grid(0.1, 0.1, 2, s_start=0.03)
    wall = make_wall("brick", "rich")
    a = make_wall_maps(wall, full, 9)
    b = make_wall_maps(wall, late, 9)
    np.testing.assert_allclose(a.albedo[60:260], b.albedo, atol=2e-3)
    np.testing.assert_allclose(a.height[60:260], b.height, atol=2e-5)


def course_period(maps: WallMaps, px_per_mm: float) -> float:
    """Period (m) of the bed joints along s, from the autocorrelation of row-mean height."""
    rows = maps.height.mean(axis=1)
    rows = rows - rows.mean()
    ac = np.correlate(rows, rows, mode="full")[len(rows) - 1 :]
    start = round(0.04 * px_per_mm * 1000)  # past the central peak
    return (start + int(np.argmax(ac[start:]))) / (px_per_mm * 1000)


def test_brick_courses_have_the_same_physical_period_at_any_resolution():
    periods = []
    for ppmm in (1, 3):
        grid = make_grid(0.47, 0.3, ppmm)
        maps = make_wall_maps(make_wall("brick", "rich", ppmm), grid, 2)
        periods.append(course_period(maps, ppmm))
    # 65 mm bricks and 10 mm mortar: 75 mm courses.
    assert periods == pytest.approx([0.075, 0.075], abs=0.002)


@pytest.mark.parametrize("material", ["brick", "cement", "copper", "corroded_steel"])
def test_the_same_wall_at_two_resolutions_shows_the_same_features(material):
    coarse_grid, fine_grid = make_grid(0.24, 0.16, 1), make_grid(0.24, 0.16, 4)
    coarse = luminance(make_wall_maps(make_wall(material, "rich", 1), coarse_grid, 6))
    fine = luminance(make_wall_maps(make_wall(material, "rich", 4), fine_grid, 6))
    fine = cv2.resize(fine, coarse.shape[::-1], interpolation=cv2.INTER_AREA)
    coarse, fine = (cv2.GaussianBlur(x, (0, 0), 2.0) for x in (coarse, fine))
    corr = np.corrcoef(coarse.ravel(), fine.ravel())[0, 1]
    assert corr > 0.8, corr


def test_fine_detail_is_band_limited_not_aliased():
    # At 1 px/mm, stainless turning marks (0.25 mm apart) must vanish instead of aliasing.
    grid = make_grid(0.1, 0.1, 1)
    maps = make_wall_maps(make_wall("stainless", "rich", 1), grid, 1)
    rows = luminance(maps).mean(axis=1)
    assert np.abs(np.diff(rows)).max() < 0.01


def sift_keypoints(lum: np.ndarray) -> int:
    img = (np.clip(lum, 0, 1) * 255 + 0.5).astype(np.uint8)
    return len(cv2.SIFT_create().detect(img, None))


def gradient_energy(lum: np.ndarray) -> float:
    gy, gx = np.gradient(lum)
    return float(np.mean(gx**2 + gy**2))


RICHNESS_GRIDS = {
    "brick": (0.45, 0.3, 1),
    "pvc": (0.128, 0.128, 4),
    "cement": (0.128, 0.128, 4),
    "copper": (0.128, 0.128, 4),
    "stainless": (0.128, 0.128, 4),
    "corroded_steel": (0.128, 0.128, 4),
}


@pytest.mark.parametrize("material", MATERIAL_NAMES)
def test_poor_walls_are_genuinely_poor_and_rich_walls_rich(material):
    perimeter, length, ppmm = RICHNESS_GRIDS[material]
    grid = make_grid(perimeter, length, ppmm)
    lum = {
        r: luminance(make_wall_maps(make_wall(material, r, ppmm), grid, 1))
        for r in ("poor", "rich")
    }
    kp = {r: sift_keypoints(v) for r, v in lum.items()}
    energy = {r: gradient_energy(v) for r, v in lum.items()}
    assert kp["poor"] <= 10, kp
    assert kp["rich"] >= 5 * kp["poor"] + 50, kp
    assert energy["rich"] > 5 * energy["poor"], energy
    assert lum["rich"].std() > 2 * lum["poor"].std()


def test_richness_is_graded_in_between():
    grid = make_grid(0.128, 0.128, 4)
    energy = [
        gradient_energy(luminance(make_wall_maps(make_wall("cement", r, 4), grid, 1)))
        for r in (0.0, 0.5, 1.0)
    ]
    assert energy[0] < energy[1] < energy[2]


def test_colour_override_sets_the_base_colour():
    blue = (0.05, 0.15, 0.6)
    maps = make_wall_maps(make_wall("pvc", "poor", colour=blue), SMALL, 1)
    mean = maps.albedo.reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(mean, blue, rtol=0.1, atol=0.01)
    default = make_wall_maps(make_wall("pvc", "poor"), SMALL, 1).albedo.reshape(-1, 3).mean(0)
    assert default[2] < default[0] * 1.05  # default PVC is grey, not blue


def test_joints_are_dark_grooved_rings_at_every_spacing():
    grid = make_grid(0.1, 0.12, 4)
    maps = make_wall_maps(make_wall("pvc", "poor", 4, joint_spacing="50 mm"), grid, 1)
    row_lum = luminance(maps).mean(axis=1)
    row_h = maps.height.mean(axis=1)
    s = grid.row_s()
    for joint in (0.05, 0.10):
        i = int(np.argmin(np.abs(s - joint)))
        assert row_lum[i] < 0.5 * np.median(row_lum)
        assert row_h[i] < -1e-4
    between = np.abs(s - 0.075) < 0.005
    assert row_lum[between].min() > 0.8 * np.median(row_lum)


def test_reducer_and_box_grids_work():
    h = 160
    perimeter = np.linspace(0.12, 0.08, h)
    reducer = AtlasGrid(2000.0, 0.0, h, 240, 0.12, perimeter, "round")
    maps = make_wall_maps(make_wall("brick", "rich"), reducer, 1)
    assert np.all(np.isfinite(maps.albedo))
    box = AtlasGrid(2000.0, 0.0, 100, 320, 0.16, np.full(100, 0.16), "box")
    maps = make_wall_maps(make_wall("cement", "rich"), box, 1)
    assert seam_rank(luminance(maps)) < 0.98


def test_texel_count_drives_the_cost_not_the_physical_size():
    # A 1 m wide atlas at 0.2 px/mm: 200 texels around, detail coarser than a texel dropped.
    grid = make_grid(1.0, 0.5, 0.2)
    maps = make_wall_maps(make_wall("corroded_steel", "rich", 0.2), grid, 1)
    assert maps.albedo.shape == (100, 200, 3)
    assert math.isfinite(float(maps.height.sum()))


def test_the_spec_accepts_exactly_the_registered_materials(tiny_dict):
    for name in MATERIALS:
        assert make_wall(name).material == name
    tiny_dict["wall"]["material"] = "marble"
    with pytest.raises(SpecError) as info:
        parse_spec(tiny_dict, "scenes/test.toml")
    message = str(info.value)
    assert message.startswith("scenes/test.toml: wall.material: ")
    assert "\n" not in message
    assert all(f"'{name}'" in message for name in MATERIALS)


def test_every_material_has_a_summary_shown_in_the_spec_reference():
    from sim.spec_docs import reference

    row = next(line for line in reference().splitlines() if line.startswith("| `material` |"))
    for name, material in MATERIALS.items():
        assert material.summary and f"`{name}` ({material.summary})" in row


@pytest.mark.parametrize(("material", "least"), [("cement", 500), ("pvc", 150)])
def test_walls_in_service_show_blotches_at_the_scale_a_360_camera_resolves(material, least):
    # At 1 px/mm a texel is about what a 1920-px 360° camera's pixel covers 0.3 m away:
    # a medium wall's soiling (colonies, dirt, lime) gives it features at that scale,
    # while a poor one stays plain (the old recipes gave 307 and 0 here).
    grid = make_grid(0.6, 0.4, 1)
    blue = {"colour": (0.05, 0.16, 0.45)} if material == "pvc" else {}
    kp = {
        r: sift_keypoints(luminance(make_wall_maps(make_wall(material, r, 1, **blue), grid, 1)))
        for r in ("poor", "medium")
    }
    assert kp["poor"] <= 10, kp
    assert kp["medium"] >= least, kp


def test_a_drain_in_service_is_textured_across_its_die_lines_between_the_blotches():
    # Die lines run along s, as every stereo baseline of a camera pushed through the drain
    # does, so they give depth nothing; the silt film and specks do. Share of 5 × 5-texel
    # windows whose luma changes along s by more than an 8-bit level (rms): the recipe
    # without the silt gave 0.22 on a medium wall.
    grid = make_grid(0.6, 0.3, 2)
    share = {}
    for r in ("poor", "medium"):
        maps = make_wall_maps(make_wall("pvc", r, 2, colour=(0.05, 0.16, 0.45)), grid, 1)
        along_s = np.diff(luminance(maps).astype(np.float32) * 255, axis=0)
        share[r] = float((cv2.boxFilter(along_s**2, -1, (5, 5)) > 1.0).mean())
    assert share["poor"] < 0.01, share
    assert share["medium"] > 0.4, share
