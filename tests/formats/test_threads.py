"""The job thread budget (formats.threads): read from the environment, kept by the
stages, handed to a sweep's steps."""

from __future__ import annotations

import pytest

from formats.errors import InputError
from formats.threads import THREADS_ENV, held_to, job_environment, thread_budget


def test_without_a_budget_every_request_stands(monkeypatch):
    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert thread_budget() is None
    assert held_to(-1) == -1 and held_to(4) == 4


def test_a_budget_holds_every_core_and_larger_requests_to_it(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "1")
    assert thread_budget() == 1
    assert held_to(-1) == 1 and held_to(2) == 1
    monkeypatch.setenv(THREADS_ENV, "3")
    assert held_to(2) == 2  # a smaller request stays


@pytest.mark.parametrize("value", ["0", "two", "-1", "1.5"])
def test_a_bad_budget_is_one_line_naming_the_variable(monkeypatch, value):
    monkeypatch.setenv(THREADS_ENV, value)
    with pytest.raises(InputError, match=rf"{THREADS_ENV}=.*whole number ≥ 1"):
        thread_budget()


def test_the_job_environment_sets_the_libraries_own_variables_too():
    assert job_environment(None) == {}
    env = job_environment(1)
    assert env[THREADS_ENV] == env["OMP_NUM_THREADS"] == env["OPENBLAS_NUM_THREADS"] == "1"


def test_a_matrix_hands_its_job_threads_to_every_job(tmp_path):
    from bench.sweep import expand, load_matrix

    path = tmp_path / "m.toml"
    path.write_text('name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n')
    assert {j.threads for j in expand(load_matrix(path))} == {None}
    path.write_text(path.read_text() + "seeds = [1, 2]\njob_threads = 1\n")
    assert {j.threads for j in expand(load_matrix(path))} == {1}
    path.write_text(path.read_text().replace("job_threads = 1", "job_threads = 0"))
    with pytest.raises(Exception, match="job_threads"):
        load_matrix(path)


def test_a_budget_holds_the_libraries_thread_pools():
    """In a fresh process (the limits are process-wide): OpenCV, Open3D and Dr.Jit."""
    import os
    import subprocess
    import sys

    code = (
        "from formats.threads import hold_libraries; hold_libraries('cv2', 'open3d', 'drjit');"
        "import cv2, open3d, drjit;"
        "print(cv2.getNumThreads(), open3d.utility.get_max_threads(), drjit.thread_count())"
    )
    env = {**os.environ, THREADS_ENV: "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1", "1", "1"]


def test_ordered_map_keeps_the_order_and_holds_to_the_budget(monkeypatch):
    import threading
    import time

    from formats.threads import ordered_map

    seen = set()

    def slow_square(x):
        seen.add(threading.get_ident())
        time.sleep(0.002 * (5 - x % 5))  # later items finish first
        return x * x

    assert list(ordered_map(slow_square, range(20))) == [x * x for x in range(20)]
    monkeypatch.setenv(THREADS_ENV, "1")
    seen.clear()
    assert list(ordered_map(slow_square, iter(range(7)), threads=-1)) == [x * x for x in range(7)]
    assert len(seen) == 1


def test_ordered_map_reads_its_input_only_a_few_items_ahead(monkeypatch):
    from formats.threads import ordered_map

    monkeypatch.setenv(THREADS_ENV, "2")
    drawn = []

    def source():
        for k in range(100):
            drawn.append(k)
            yield k

    out = ordered_map(lambda x: x, source())
    assert next(out) == 0
    assert len(drawn) <= 4 * 2 + 1  # not the whole input at once
