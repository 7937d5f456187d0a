"""`borebench run tiny-laser --method laser-profile` end to end: the laser rendered by
Mitsuba, calibrated from the rendered reference-pipe clip, rings extracted from the video,
triangulated, placed by the robot's steps and scored against the truth."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BOREBENCH = Path(sys.executable).with_name("borebench")


def borebench(*args):
    return subprocess.run([str(BOREBENCH), *args], capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def laser_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("laser") / "out"
    result = borebench("run", "tiny-laser", "--method", "laser-profile", "-o", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    return out


def test_laser_profile_runs_and_is_scored_as_a_profiler(laser_run):
    run = laser_run / "run"
    record = json.loads((run / "run.json").read_text())
    assert record["status"] == "complete"
    for name in ("profiles.npz", "laser.json", "mesh.ply", "sparse", "laser_calibration.json"):
        assert (run / name).exists(), name
    calibration = json.loads((run / "laser_calibration.json").read_text())
    assert calibration["calibrated"] is True  # from observed/calibration/laser/
    metrics = {
        m["name"]: m["value"] for m in json.loads((run / "scores.json").read_text())["metrics"]
    }
    # Sanity on a 128 × 96 render of a 20 mm pipe, not the accuracy goals (the bench
    # measures those on stainless-80mm).
    assert metrics["profile.usable_fraction"] >= 0.9
    assert metrics["profile.extraction_error_median"] < 0.6  # px
    assert metrics["profile.diameter_error"] < 0.2e-3
    assert metrics["profile.error_mean"] < 0.5e-3
    # Calibrated from the clip: closer to the rendered laser than its nominal 1.1° tilt.
    assert metrics["profile.calibration_tilt_error"] < 0.5 * 3.14159 / 180
    assert metrics["surface.mesh_coverage"] > 0.8


def test_truth_stripes_and_laser_files_are_in_the_dataset(laser_run):
    dataset = laser_run / "dataset"
    truth_laser = json.loads((dataset / "truth" / "laser.json").read_text())
    nominal = json.loads((dataset / "observed" / "laser.json").read_text())
    assert truth_laser["pitch_deg"] != 0 and nominal["pitch_deg"] == 0
    steps = json.loads((dataset / "observed" / "steps.json").read_text())
    assert len(list((dataset / "truth" / "stripes").glob("*.npz"))) == len(steps["positions_m"])


def test_scoring_the_rings_as_another_tools_files_gives_the_same_profile_scores(
    laser_run, tmp_path
):
    run, dataset = laser_run / "run", laser_run / "dataset"
    target = tmp_path / "scores.json"
    args = ["--profiles", str(run / "profiles.npz"), "--trajectory", str(run / "sparse")]
    result = borebench("score", str(dataset), *args, "--metric-scale", "-o", str(target))
    assert result.returncode == 0, result.stderr[-2000:]
    own = {m["name"]: m["value"] for m in json.loads((run / "scores.json").read_text())["metrics"]}
    theirs = {m["name"]: m["value"] for m in json.loads(target.read_text())["metrics"]}
    for name in (
        "profile.usable_fraction",
        "profile.extraction_error_median",
        "profile.diameter_error",
        "profile.calibration_tilt_error",
    ):
        assert theirs[name] == own[name], name
