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


@pytest.mark.slow
def test_report_of_the_quick_sweep_renders_in_chromium(quick, tmp_path):
    import shutil

    result = borebench("report", str(quick / "results.sqlite"), "-o", str(tmp_path / "rep"))
    assert result.returncode == 0, result.stderr[-2000:]
    index = tmp_path / "rep" / "index.html"
    html = index.read_text()
    assert "tiny" in html and "<svg" in html and "<img" in html
    if shutil.which("chromium") is None:
        pytest.skip("chromium not installed: run scripts/setup.sh")
    dom = subprocess.run(
        [
            "chromium",
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=5000",
            "--dump-dom",
            index.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    assert 'data-images-loaded="' in dom
    loaded = dom.split('data-images-loaded="')[1].split('"')[0]
    total = dom.split('data-images-total="')[1].split('"')[0]
    assert int(loaded) == int(total) >= 2  # panorama and atlas thumbnails at least


def test_export_then_score_the_files_of_another_tool(tiny_dataset, tmp_path):
    made = borebench("export", str(tiny_dataset), "-f", "tum", "-o", str(tmp_path / "tum"))
    assert made.returncode == 0, made.stderr[-2000:]
    scored = borebench(
        "score",
        str(tiny_dataset),
        "--trajectory",
        str(tmp_path / "tum" / "trajectory.tum"),
        "-o",
        str(tmp_path / "scores.json"),
    )
    assert scored.returncode == 0, scored.stderr[-2000:]
    metrics = {
        m["name"]: m["value"] for m in json.loads((tmp_path / "scores.json").read_text())["metrics"]
    }
    assert metrics["trajectory.registered_fraction"] == 1.0
    assert metrics["trajectory.ate_rmse_sim3"] < 1e-9
