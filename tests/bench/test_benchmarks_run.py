"""The performance suite (bench/benchmarks) still runs: its quick benchmarks once each,
without timing (a benchmark broken by an edit elsewhere fails here, not at the next
measurement)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
QUICK = ("test_kernels.py", "test_reproject_throughput.py", "test_unwrap_throughput.py")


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
