"""Sweep scaling as issue 15 defines it: the quick matrix (`tiny` × videoscope-unwrap at
4 spp) over six seeds on a local Dask cluster of one and of two workers, each job held
to one thread (`job_threads = 1`: Dr.Jit, OpenCV, pycolmap, OpenMP and BLAS), so that
what a second worker fails to buy is the harness's own overhead; efficiency =
T(1) / (2 · T(2)). Not a timed test: the figures are printed and kept in the benchmark's
extra_info. The jobs' datasets are rendered afresh for each cluster size (separate sweep
folders), so both times include rendering."""

from __future__ import annotations

import time

import pytest

from bench.sweep import load_matrix, run_sweep

SEEDS = [7, 8, 9, 10, 11, 12]
MATRIX = (
    'name = "scaling"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
    f"seeds = {SEEDS}\njob_threads = 1\n[render]\nspp = 4\n"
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
        assert progress.done + progress.failed == len(SEEDS)
        complete[workers] = progress.done
    efficiency = seconds[1] / (2 * seconds[2])
    benchmark.extra_info.update(
        seconds_1_worker=seconds[1],
        seconds_2_workers=seconds[2],
        efficiency=efficiency,
        complete_jobs=complete,
    )
    print(
        f"\nsweep of {len(SEEDS)} tiny jobs, one thread each: 1 worker {seconds[1]:.1f} s, "
        f"2 workers {seconds[2]:.1f} s, efficiency {efficiency:.2f}"
    )
    benchmark.pedantic(lambda: None, rounds=1)
