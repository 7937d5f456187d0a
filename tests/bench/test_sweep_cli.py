"""`borebench sweep`, `history` and `gate` end to end on the quick matrix (what CI runs
on every submission, with the gates)."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

BOREBENCH = Path(sys.executable).with_name("borebench")
BENCH = Path(__file__).resolve().parents[2] / "bench"


def borebench(*args):
    return subprocess.run([str(BOREBENCH), *args], capture_output=True, text=True, timeout=1800)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick") / "sweep"
    result = borebench("sweep", str(BENCH / "quick.toml"), "-o", str(out))
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return out


@pytest.mark.slow
def test_quick_matrix_passes_the_shipped_gates(quick, tmp_path):
    junit = tmp_path / "gates.xml"
    result = borebench("gate", str(quick / "results.sqlite"), "--junit", str(junit))
    assert result.returncode == 0, result.stdout[-3000:]
    suite = ET.parse(junit).getroot()
    assert int(suite.get("tests")) >= 4 and int(suite.get("failures")) == 0


@pytest.mark.slow
def test_history_shows_the_sweep_and_exports_it(quick, tmp_path):
    db = str(quick / "results.sqlite")
    shown = borebench("history", db)
    assert shown.returncode == 0 and "surface.panorama_coverage" in shown.stdout
    over = borebench("history", db, "--metric", "trajectory.ate_rmse_sim3")
    assert over.returncode == 0 and "tiny" in over.stdout
    exported = borebench("history", db, "--export", str(tmp_path / "quick.json"))
    assert exported.returncode == 0
    data = json.loads((tmp_path / "quick.json").read_text())
    assert data["sweep"] == "quick" and data["jobs"][0]["status"] == "complete"


@pytest.mark.slow
def test_rerun_skips_and_a_regression_fails_the_gate(quick, tmp_path):
    again = borebench("sweep", str(BENCH / "quick.toml"), "-o", str(quick))
    assert again.returncode == 0 and "1 done before" in again.stdout
    db = str(quick / "results.sqlite")
    baseline = tmp_path / "baseline.json"
    made = borebench("gate", db, "--baseline", str(baseline), "--update-baseline")
    assert made.returncode == 0 and baseline.is_file()
    # Against itself every relative rule holds ...
    assert borebench("gate", db, "--baseline", str(baseline)).returncode == 0
    # ... against a baseline whose panorama was 10 % larger, the area rule fails.
    data = json.loads(baseline.read_text())
    for row in data["metrics"]:
        if row["name"] == "surface.panorama_area":
            row["value"] *= 1.1
    baseline.write_text(json.dumps(data))
    worse = borebench("gate", db, "--baseline", str(baseline))
    assert worse.returncode == 1 and "FAIL" in worse.stdout
    assert "surface.panorama_area" in worse.stdout


def test_unknown_history_file_is_one_line(tmp_path):
    result = borebench("history", str(tmp_path / "none.sqlite"))
    assert result.returncode == 1
    assert "none.sqlite" in result.stderr and len(result.stderr.strip().splitlines()) == 1
