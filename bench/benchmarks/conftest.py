"""Benchmarks (pytest-benchmark). Run: python -m pytest bench/benchmarks --benchmark-enable

A benchmark may name itself part of a ratio through `extra_info`: `ratio` (the ratio's
name) and `role` ("numerator" or "denominator"). Ratios of the mean times of one run are
added to the JSON report under "ratios" and printed at the end.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BOREBENCH = str(Path(sys.executable).with_name("borebench"))


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory) -> tuple[Path, Path]:
    """The `tiny` dataset and its default videoscope-unwrap run, made once."""
    root = tmp_path_factory.mktemp("tiny-run")
    dataset, run = root / "tiny", root / "run"
    subprocess.run([BOREBENCH, "render", "tiny", "-o", str(dataset)], check=True)
    subprocess.run([BOREBENCH, "reconstruct", str(dataset), "-o", str(run)], check=True)
    return dataset, run


@pytest.fixture
def per_second(benchmark):
    """Record `extra_info[key] = count / mean time` once the benchmark ran; nothing when
    benchmarks are disabled (a smoke run: pytest-benchmark keeps no stats then)."""

    def record(key: str, count: float) -> None:
        if benchmark.stats is not None:
            benchmark.extra_info[key] = count / benchmark.stats.stats.mean

    return record


def ratios(benchmarks) -> dict[str, float]:
    parts: dict[str, dict[str, float]] = {}
    for b in benchmarks:
        info = getattr(b, "extra_info", {}) or {}
        if "ratio" in info and getattr(b, "stats", None):
            parts.setdefault(info["ratio"], {})[info["role"]] = b.stats.mean
    return {
        name: p["numerator"] / p["denominator"]
        for name, p in parts.items()
        if {"numerator", "denominator"} <= set(p)
    }


def pytest_benchmark_update_json(config, benchmarks, output_json):
    output_json["ratios"] = ratios(benchmarks)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    session = getattr(config, "_benchmarksession", None)
    found = ratios(session.benchmarks) if session is not None else {}
    if found:
        terminalreporter.section("benchmark ratios")
        for name, value in found.items():
            terminalreporter.write_line(f"{name}: {value:.3f}")
