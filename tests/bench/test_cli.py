"""The real `borebench` command line, end to end on a tiny render."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BOREBENCH = Path(sys.executable).with_name("borebench")


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BOREBENCH), *args], capture_output=True, text=True, cwd=cwd, timeout=600
    )


def test_scenes_lists_every_preset_one_line_each():
    result = run("scenes")
    assert result.returncode == 0, result.stderr
    presets = sorted(p.stem for p in (Path(__file__).parents[2] / "scenes").glob("*.toml"))
    lines = [line for line in result.stdout.splitlines() if line.strip()]
    assert len(lines) == len(presets)
    for name, line in zip(presets, lines, strict=True):
        assert line.startswith(name)


def test_render_tiny_end_to_end(tmp_path):
    out = tmp_path / "tiny"
    result = run(
        "render", "tiny", "-o", str(out), "--frames", "3", "--resolution", "96x96", "--spp", "2"
    )
    assert result.returncode == 0, result.stderr
    assert str(out) in result.stdout and "observed/video.mp4" in result.stdout
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["frames"] == 3 and meta["spec"]["render"]["spp"] == 2
    assert meta["resolved"]["probe"]["camera"]["width"] == 96
    # Again without --overwrite: refused, in one line, and the dataset is untouched.
    again = run("render", "tiny", "-o", str(out), "--frames", "3")
    assert again.returncode == 1
    assert "already exists" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    assert json.loads((out / "metadata.json").read_text()) == meta


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["render", "no-such-scene", "-o", "x"], "not a scene file nor a preset"),
        (["render", "BAD", "-o", "x"], "pipe.diameter: expected a length with a unit"),
    ],
)
def test_bad_input_is_one_line_exit_1(tmp_path, args, message):
    bad = tmp_path / "bad.toml"
    tiny = (Path(__file__).parents[2] / "scenes" / "tiny.toml").read_text()
    bad.write_text(tiny.replace('diameter = "20 mm"', "diameter = 20"))
    args = [str(bad) if a == "BAD" else a for a in args]
    result = run(*args, cwd=tmp_path)
    assert result.returncode == 1
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
