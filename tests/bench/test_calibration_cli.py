"""Calibration end to end through the real CLI: `tiny` with a datasheet error on its
camera and a rendered checkerboard clip; `reconstruct` (calibrate.source=auto, the
default) calibrates from the clip, every later stage uses that camera, and `score`
measures the calibration against truth/camera.json beside the nominal camera's error."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BOREBENCH = Path(sys.executable).with_name("borebench")
SCENES = Path(__file__).resolve().parents[2] / "scenes"
ERROR = "{ focal = 0.02, principal_point = 0.01, distortion = 0.01 }"


def borebench(*args):
    return subprocess.run([str(BOREBENCH), *args], capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibrated")
    text = (SCENES / "tiny.toml").read_text()
    assert 'shutter = "5 ms"\n' in text
    text = text.replace('shutter = "5 ms"\n', f'shutter = "5 ms"\ncalibration_error = {ERROR}\n')
    text += '\n[probe.camera.calibration_clip]\nsquare = "1 mm"\nframes = 16\nspp = 8\n'
    scene = root / "tiny-calibrated.toml"
    scene.write_text(text)
    dataset, run = root / "dataset", root / "run"
    for args in (
        ("render", str(scene), "-o", str(dataset), "--spp", "4"),
        ("reconstruct", str(dataset), "-o", str(run)),
        ("score", str(dataset), str(run)),
    ):
        result = borebench(*args)
        assert result.returncode == 0, f"{args[0]}: {result.stderr[-2000:]}"
    return dataset, run


def test_the_method_runs_on_the_calibrated_camera(calibrated):
    dataset, run = calibrated
    record = json.loads((run / "calibration.json").read_text())
    assert record["source"] == "checkerboard" and record["model"] == "OPENCV_FISHEYE"
    assert len(record["frames_used"]) >= 12
    camera = json.loads((run / "camera.json").read_text())
    nominal = json.loads((dataset / "observed" / "camera.json").read_text())
    assert camera["params"] == record["camera"]["params"] != nominal["params"]
    # The SfM model the later stages read holds the calibrated camera, not the nominal one.
    import pycolmap

    model = pycolmap.Reconstruction(str(run / "sparse"))
    assert model.cameras[1].params == pytest.approx(camera["params"])


def test_the_calibration_recovers_the_known_intrinsic_error(calibrated):
    _, run = calibrated
    scores = json.loads((run / "scores.json").read_text())
    metrics = {m["name"]: m["value"] for m in scores["metrics"]}
    print({k: v for k, v in metrics.items() if k.startswith("calibration.")})
    # The nominal camera is 2 % off in focal (41 px at the rim of this 150° lens); the
    # clip's 16 small views bring it under a pixel over the whole image (0.46 px, focal
    # 0.22 % when written). The real-size goals (0.3 px, 0.2 %) are measured on
    # copper-15mm's clip (docs/results-003.md).
    assert metrics["calibration.nominal_max_displacement_px"] > 10.0
    assert metrics["calibration.max_displacement_px"] < 1.0
    assert metrics["calibration.focal_error"] < 0.005
    assert metrics["calibration.principal_point_error"] < 0.5
    assert metrics["calibration.reprojection_rms_px"] < 0.3
    assert metrics["trajectory.registered_fraction"] > 0.8
