"""Sweep scaling: the same small matrix (four `tiny` jobs) on a local Dask cluster of one
and of two workers; efficiency = T(1) / (2 · T(2)). Not a timed test: the figures are
printed and kept in the benchmark's extra_info.

On a 2-core machine each job already renders and runs SfM on both cores, so two workers
compete for them: the efficiency says how much a second worker still buys there."""

from __future__ import annotations

import time

import pytest

from bench.sweep import load_matrix, run_sweep

MATRIX = (
    'name = "scaling"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
    "seeds = [7, 8, 9, 10]\n[render]\nspp = 4\n"
)


@pytest.mark.slow
def test_sweep_scaling_one_vs_two_dask_workers(benchmark, tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(MATRIX)
    matrix = load_matrix(path)
    seconds, complete = {}, {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        progress = run_sweep(matrix, tmp_path / f"w{workers}", dask_workers=workers)
        seconds[workers] = time.perf_counter() - t0
        assert progress.done + progress.failed == 4
        complete[workers] = progress.done
    efficiency = seconds[1] / (2 * seconds[2])
    benchmark.extra_info.update(
        seconds_1_worker=seconds[1],
        seconds_2_workers=seconds[2],
        efficiency=efficiency,
        complete_jobs=complete,
    )
    print(
        f"\nsweep of 4 tiny jobs: 1 worker {seconds[1]:.1f} s, 2 workers {seconds[2]:.1f} s, "
        f"efficiency {efficiency:.2f}"
    )
    benchmark.pedantic(lambda: None, rounds=1)
