"""Run-to-run spread: `borebench repeat` runs a method several times on one dataset; with
SfM on one thread pycolmap repeats its trajectory exactly."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bench.spread import metric_spread, read_spreads

BOREBENCH = Path(sys.executable).with_name("borebench")


def scores(*pairs):
    return {"metrics": [{"name": n, "value": v, "unit": "1", "params": {}} for n, v in pairs]}


def test_metric_spread_is_each_metrics_range_and_deviation():
    s = metric_spread(
        [
            scores(("geometry.fscore", 0.30), ("trajectory.ate_rmse_sim3", 1e-4)),
            scores(("geometry.fscore", 0.34), ("trajectory.ate_rmse_sim3", float("nan"))),
            scores(("geometry.fscore", 0.32)),
        ]
    )
    f = s["geometry.fscore"]
    assert f["n"] == 3 and f["range"] == pytest.approx(0.04) and f["mean"] == pytest.approx(0.32)
    assert f["std"] == pytest.approx(0.02)
    assert s["trajectory.ate_rmse_sim3"] == {
        "n": 1,
        "values": [1e-4],
        "mean": 1e-4,
        "std": 0.0,
        "min": 1e-4,
        "max": 1e-4,
        "range": 0.0,
    }


@pytest.mark.slow
def test_repeat_on_tiny_with_one_sfm_thread_repeats_the_trajectory(tiny_dataset, tmp_path):
    out = tmp_path / "rep"
    args = [BOREBENCH, "repeat", str(tiny_dataset), "--times", "2", "-o", str(out)]
    result = subprocess.run([*args, "--set", "sfm.threads=1"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    data = json.loads((out / "spread.json").read_text())
    assert data["scene"] == "tiny" and data["scored"] == 2 and data["failed"] == []
    for name in ("trajectory.ate_rmse_sim3", "trajectory.scale_error", "fit.diameter_error"):
        assert data["metrics"][name]["n"] == 2 and data["metrics"][name]["range"] == 0.0, name
    assert (out / "run-1" / "scores.json").is_file() and (out / "run-2" / "scores.json").is_file()
    spreads = read_spreads([out / "spread.json"])
    assert spreads[("tiny", "videoscope-unwrap", "trajectory.ate_rmse_sim3")] == 0.0
