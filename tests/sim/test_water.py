"""Standing water's surface: its grid, its colour, what floats on it, the floating leaves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.centreline import build_centreline
from sim.geometry import build_water
from sim.paint import leaf_layout, leaves_seed, perimeter_fraction, under_water
from sim.scene import build_scene_model
from sim.seeding import stream_seed
from sim.spec import Spec, parse_spec
from sim.water import (
    WATER_COLOUR_CLEAR,
    WATER_COLOUR_MUDDY,
    WATER_ROUGHNESS,
    make_water_maps,
    water_grid,
)

DIAMETER = 0.1
DEPTH = 0.02
LEAVES = {"count": 12, "size": "15 mm", "s_start": "20 mm", "s_end": "280 mm", "spread": "150 deg"}


def make_spec(water: dict | None = None, leaves: dict | None = None) -> Spec:
    data = {
        "name": "water-test",
        "pipe": {
            "section": "round",
            "diameter": f"{DIAMETER * 1000:g} mm",
            "segments": [{"type": "straight", "length": "0.3 m"}],
        },
        "wall": {"material": "cement", "atlas_resolution": "2 px/mm"},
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
    if water is not None:
        data["water"] = {"depth": f"{DEPTH * 1000:g} mm", "s_start": "0.15 m"} | water
    if leaves is not None:
        data["leaves"] = leaves
    return parse_spec(data)


def water_maps(spec: Spec, seed: int = 5):
    cl = build_centreline(spec.pipe)
    grid = water_grid(spec, cl)
    return make_water_maps(spec, cl, grid, seed, leaves_seed(1)), grid


def test_the_water_grid_spans_the_chord_at_its_depth_and_its_own_stretch():
    spec = make_spec({})
    cl = build_centreline(spec.pipe)
    grid = water_grid(spec, cl)
    r = DIAMETER / 2
    chord = 2 * math.sqrt(r**2 - (r - DEPTH) ** 2)
    assert grid.perimeter_m == pytest.approx(chord, rel=1e-6)
    assert grid.width_px == round(chord * 2000)
    assert grid.s_start == pytest.approx(0.15)
    assert grid.height_px / grid.px_per_m == pytest.approx(0.15)
    mesh = build_water(spec, cl, 0.01)
    assert mesh.uv[:, 1].min() == 0 and mesh.uv[:, 1].max() == pytest.approx(1)
    assert sorted(set(mesh.uv[:, 0].tolist())) == [0.0, 1.0]


def test_clear_still_water_is_dark_and_even_and_turbid_water_is_clouded_with_silt():
    clear, _ = water_maps(make_spec({"turbidity": 0.0, "floating": 0.0}))
    assert np.allclose(clear.albedo, WATER_COLOUR_CLEAR, atol=1e-6)
    assert np.all(clear.roughness == np.float32(WATER_ROUGHNESS))
    muddy, _ = water_maps(make_spec({"turbidity": 1.0, "floating": 0.0}))
    mean = muddy.albedo.reshape(-1, 3).mean(axis=0)
    # The clouds scale the muddy colour's brightness, not its hue.
    assert mean / mean[0] == pytest.approx(WATER_COLOUR_MUDDY / WATER_COLOUR_MUDDY[0], rel=1e-3)
    assert mean[0] == pytest.approx(WATER_COLOUR_MUDDY[0], rel=0.3)
    assert 0.05 < muddy.albedo[..., 0].std() / mean[0] < 0.5


def test_film_foam_and_debris_cover_more_of_the_surface_the_more_floats():
    covered = []
    for amount in (0.0, 0.5, 1.0):
        maps, _ = water_maps(make_spec({"turbidity": 0.7, "floating": amount}))
        covered.append(float((maps.roughness > 2 * WATER_ROUGHNESS).mean()))
    assert covered[0] == 0.0
    assert 0.05 < covered[1] < covered[2] < 0.6
    assert np.all(maps.height == 0) and np.all(maps.metallic == 0)  # flat, no leaves asked


def test_the_same_seed_gives_the_same_surface_and_another_seed_another():
    spec = make_spec({})
    a, _ = water_maps(spec, seed=5)
    b, _ = water_maps(spec, seed=5)
    c, _ = water_maps(spec, seed=6)
    assert np.array_equal(a.albedo, b.albedo) and np.array_equal(a.roughness, b.roughness)
    assert not np.array_equal(a.albedo, c.albedo)


def test_leaves_that_fall_where_the_water_is_float_on_it_and_leave_the_wall():
    wet = build_scene_model(make_spec({"floating": 0.0}, LEAVES))
    dry = build_scene_model(make_spec(None, LEAVES))
    layout = leaf_layout(
        wet.spec, wet.spec.leaves, leaves_seed(stream_seed(wet.spec.seed, "paint"))
    )
    afloat = [leaf for leaf in layout if under_water(wet.spec, leaf.s, leaf.theta)]
    assert 0 < len(afloat) < len(layout)
    wall_wet, wall_dry = wet.surface("wall")[0].maps, dry.surface("wall")[0].maps
    water = wet.surface("water")[0].maps
    wgrid = water_grid(wet.spec, wet.centreline)
    for leaf in layout:
        i = int((leaf.s - wet.grid.s_start) * wet.grid.px_per_m)
        j = int(perimeter_fraction(wet.spec.pipe, leaf.s, leaf.theta) * wet.grid.width_px)
        same_wall = np.array_equal(wall_wet.albedo[i, j], wall_dry.albedo[i, j])
        assert same_wall != (leaf in afloat)
        if leaf in afloat:
            half = wgrid.perimeter_m / 2
            u = (DIAMETER / 2 * math.sin(leaf.theta) + half) / (2 * half)
            wi = int((leaf.s - wgrid.s_start) * wgrid.px_per_m)
            wj = min(int(u * wgrid.width_px), wgrid.width_px - 1)
            assert water.roughness[wi, wj] == pytest.approx(0.55, abs=1e-3)  # the leaf's coat
