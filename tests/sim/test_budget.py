"""Renders that would not fit are refused before anything is built: more frames than a
sane limit, or a wall atlas beyond the machine's memory; one line naming the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sim.budget import ATLAS_BYTES_PER_PX, MAX_FRAMES, check_budget, estimate
from sim.render import render_dataset
from sim.spec import SpecError, parse_spec

SCENES = Path(__file__).resolve().parents[2] / "scenes"
BOREBENCH = Path(sys.executable).with_name("borebench")


def test_the_estimate_of_tiny(tiny_dict):
    budget = estimate(parse_spec(tiny_dict))
    assert budget.frames == 20
    w, h = budget.atlas_px  # 8 px/mm over 100 mm along, 62.8 mm around
    assert (w, h) == (503, 800)
    assert budget.atlas_bytes == w * h * ATLAS_BYTES_PER_PX


def test_two_hundred_thousand_frames_are_refused_before_rendering(tiny_dict, tmp_path):
    tiny_dict["motion"]["speed"] = "0.002 mm/s"  # 40 mm at 10 Hz: 200,000 frames
    spec = parse_spec(tiny_dict)
    with pytest.raises(SpecError) as err:
        render_dataset(spec, tmp_path / "out")
    message = str(err.value)
    assert "200000 frames" in message and f"limit of {MAX_FRAMES}" in message
    assert "--frames N" in message and "\n" not in message
    assert not (tmp_path / "out").exists()
    # --frames caps it: the same spec with render.frames is within the limit.
    tiny_dict["render"]["frames"] = 5
    assert check_budget(parse_spec(tiny_dict)).frames == 5


def test_an_atlas_beyond_the_memory_is_refused_naming_the_field(tiny_dict):
    tiny_dict["wall"]["atlas_resolution"] = "200 px/mm"  # 20000 x 12566 px
    spec = parse_spec(tiny_dict)
    with pytest.raises(SpecError) as err:
        check_budget(spec, memory=16 * 10**9)
    message = str(err.value)
    assert "wall.atlas_resolution 200 px/mm makes a 12566 x 20000 px wall atlas" in message
    assert "more than this machine's 16 GB allow" in message and "\n" not in message
    assert check_budget(spec, memory=10**12).atlas_px == (12566, 20000)


def test_the_cli_refuses_in_one_line_with_exit_1(tmp_path):
    text = (SCENES / "tiny.toml").read_text()
    assert 'speed = "20 mm/s"' in text
    scene = tmp_path / "long.toml"
    scene.write_text(text.replace('speed = "20 mm/s"', 'speed = "0.002 mm/s"'))
    result = subprocess.run(
        [str(BOREBENCH), "render", str(scene), "-o", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 1
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "200000 frames" in lines[0], result.stderr
