"""Scene spec validation: errors name the file and the field; presets all validate."""

from __future__ import annotations

import math
import re

import pytest

from sim.spec import SCENES_DIR, SpecError, apply_overrides, load_spec, parse_spec
from sim.units import parse_quantity


def error_of(data: dict) -> str:
    with pytest.raises(SpecError) as info:
        parse_spec(data, "scenes/test.toml")
    return str(info.value)


def test_units_are_parsed_into_si():
    assert parse_quantity("15 mm", "length") == pytest.approx(0.015)
    assert parse_quantity("90 deg", "angle") == pytest.approx(math.pi / 2)
    assert parse_quantity("20 mm/s", "speed") == pytest.approx(0.02)
    assert parse_quantity("30 fps", "frequency") == pytest.approx(30.0)
    assert parse_quantity("20 px/mm", "resolution") == pytest.approx(20000.0)
    assert parse_quantity("0.05 W/sr", "intensity") == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d["pipe"].update(diameter=20), "pipe.diameter: expected a length with a unit"),
        (lambda d: d["pipe"].update(diameter="20"), "pipe.diameter: expected a length with a unit"),
        (lambda d: d["pipe"].update(diameter="20 s"), "pipe.diameter: expected a length such as"),
        (lambda d: d["pipe"].update(diameter="-5 mm"), "pipe.diameter: Input should be greater"),
        (lambda d: d["pipe"].update(colour="red"), "pipe.colour: unknown key"),
        (lambda d: d.pop("wall"), "wall: required field is missing"),
        (lambda d: d["render"].update(spp="many"), "render.spp: Input should be a valid integer"),
        (
            lambda d: d["pipe"]["segments"].append(
                {"type": "bend", "radius": "5 mm", "angle": "90 deg", "toward": "left"}
            ),
            "pipe.segments[1]: bend radius 5 mm must exceed half the section size",
        ),
        (
            lambda d: d["pipe"]["segments"].append({"type": "elbow", "length": "1 m"}),
            "pipe.segments[1]: Input tag 'elbow'",
        ),
        (lambda d: d["defects"][0].update(theta="90"), "defects[0].theta: expected an angle"),
        (
            lambda d: d["probe"]["camera"].update(model="EQUIRECTANGULAR"),
            "probe.camera: an EQUIRECT",
        ),
        (
            lambda d: d["probe"]["camera"].update(stitch={"baseline": "40 mm", "distance": "1 m"}),
            "probe.camera: 'stitch' is for an EQUIRECTANGULAR camera, not OPENCV_FISHEYE",
        ),
        (
            lambda d: d["probe"]["camera"].update(width=255),
            "probe.camera: width and height must be even",
        ),
        (lambda d: d["motion"].update(offset="9.5 mm"), "motion: offset + drift + 3x shake"),
        (
            lambda d: d["motion"].update(length="200 mm"),
            "motion: start + travel (205 mm) runs past",
        ),
        (
            lambda d: d["motion"]["shake"][0].update(frequencies=["5 Hz", "1 Hz"]),
            "motion.shake[0]: frequencies must be [low, high]",
        ),
        (lambda d: d["wall"].update(richness=2.0), "wall.richness:"),
    ],
)
def test_bad_specs_give_one_line_errors_naming_file_and_field(tiny_dict, mutate, expected):
    mutate(tiny_dict)
    message = error_of(tiny_dict)
    assert message.startswith("scenes/test.toml: ")
    assert expected in message
    assert "\n" not in message


def test_unknown_preset_lists_the_presets():
    with pytest.raises(SpecError, match="presets: .*tiny"):
        load_spec("no-such-scene")


def test_a_folder_named_like_a_preset_does_not_hide_it(tmp_path, monkeypatch):
    from sim.spec import resolve_scene_path

    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny").mkdir()  # e.g. `borebench render tiny -o tiny` made it
    assert resolve_scene_path("tiny") == SCENES_DIR / "tiny.toml"
    (tmp_path / "mine").mkdir()
    with pytest.raises(SpecError, match="mine: no such scene file"):
        resolve_scene_path("mine")


def test_every_preset_validates():
    names = [p.stem for p in sorted(SCENES_DIR.glob("*.toml"))]
    assert "tiny" in names
    for name in names:
        spec = load_spec(name)
        assert spec.name == name


def test_overrides_scale_explicit_params(tiny_dict):
    tiny_dict["probe"]["camera"].pop("fov")
    tiny_dict["probe"]["camera"]["params"] = [100.0, 100.0, 128.0, 128.0, 0.0, 0.0, 0.0, 0.0]
    apply_overrides(tiny_dict, resolution=(512, 512), spp=2, frames=3, seed=11)
    spec = parse_spec(tiny_dict)
    assert spec.probe.camera.params[:4] == (200.0, 200.0, 256.0, 256.0)
    assert (spec.render.spp, spec.render.frames, spec.seed) == (2, 3, 11)


def test_spec_hash_follows_content(tiny_dict):
    a = parse_spec(tiny_dict).spec_hash()
    assert parse_spec(tiny_dict).spec_hash() == a
    tiny_dict["seed"] = 8
    assert parse_spec(tiny_dict).spec_hash() != a


def test_reference_page_is_in_step_with_the_model():
    from sim.spec_docs import reference

    page = (SCENES_DIR.parent / "docs" / "scene-spec.md").read_text()
    assert page == reference(), "regenerate: python -m sim.spec_docs > docs/scene-spec.md"


def test_reference_page_documents_every_field():
    from pydantic import BaseModel

    from sim import spec as spec_module
    from sim.spec_docs import reference

    page = reference()
    models = [
        m
        for m in vars(spec_module).values()
        if isinstance(m, type)
        and issubclass(m, BaseModel)
        and m.__module__ == spec_module.__name__
        and not m.__name__.startswith("_")
    ]
    for model in models:
        assert f"## {model.__name__}" in page
        for name in model.model_fields:
            assert f"| `{name}` |" in page


def test_set_changes_any_field_by_its_path_and_validates_it():
    from sim.spec import parse_spec_changes

    changes = parse_spec_changes(
        ["wall.richness=0.2", "motion.offset=3 mm", "motion.shake.0.translation=0.4 mm"]
    )
    assert changes == {
        "wall.richness": 0.2,
        "motion.offset": "3 mm",
        "motion.shake.0.translation": "0.4 mm",
    }
    spec = load_spec("tiny", changes=changes)
    assert spec.wall.richness_value() == pytest.approx(0.2)
    assert spec.motion.offset == pytest.approx(0.003)
    assert spec.motion.shake[0].translation == pytest.approx(0.0004)
    assert spec.spec_hash() != load_spec("tiny").spec_hash()


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("wall.richnes=0.2", "wall.richnes: unknown key"),
        ("wall.richness=3", "wall.richness: Input should be"),
        ("wall.richness.x=1", "a value stands before 'x'"),
        ("motion.shake.5.translation=1 mm", "'5' is not an entry of the 1 there"),
        ("=1", "expected FIELD.PATH=VALUE"),
        ("wall..richness=1", "expected FIELD.PATH=VALUE"),
    ],
)
def test_a_bad_set_is_one_line_naming_the_field(item, message):
    from sim.spec import parse_spec_changes

    with pytest.raises(SpecError, match=re.escape(message)) as err:
        load_spec("tiny", changes=parse_spec_changes([item]))
    assert "\n" not in str(err.value)
