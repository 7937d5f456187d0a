"""The performance suite (bench/benchmarks) still runs: its quick benchmarks once each,
without timing (a benchmark broken by an edit elsewhere fails here, not at the next
measurement)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
QUICK = (
    "test_kernels.py",
    "test_laser_throughput.py",
    "test_reproject_throughput.py",
    "test_render_throughput.py",
    "test_score_cost.py",
    "test_unwrap_stages.py",
    "test_unwrap_throughput.py",
)
# Left to `scripts/perf.sh`: test_sweep_scaling.py (two real Dask sweeps of six jobs,
# 3–4 min here; the sweep path it times runs in test_sweep_cli.py). It is still
# collected below, so an edit that breaks its imports or fixtures fails here.


def test_the_quick_benchmarks_run_once():
    paths = [str(ROOT / "bench" / "benchmarks" / name) for name in QUICK]
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            *paths,
            "-q",
            "--benchmark-disable",
            "-p",
            "no:cacheprovider",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout[-3000:]
    assert " passed" in result.stdout and "skipped" not in result.stdout


def test_every_benchmark_collects():
    folder = ROOT / "bench" / "benchmarks"
    names = sorted(p.name for p in folder.glob("test_*.py"))
    assert set(QUICK) <= set(names)
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            str(folder),
            "--collect-only",
            "-q",
            "-p",
            "no:cacheprovider",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:]
    for name in names:
        assert name in result.stdout, name
