"""How many threads one process may use. A sweep that holds each job to its cores sets
BOREBENCH_THREADS (and OpenMP's and the BLAS libraries' own variables, read when they
load) in the job's environment; Dr.Jit, OpenCV, Open3D (oneTBB), SciPy's trees and
pycolmap's stages keep to it. The video encoder keeps its fixed 2 threads (x264's output
depends on its thread count). Unset: every core."""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from .errors import InputError

THREADS_ENV = "BOREBENCH_THREADS"
# Read by the libraries themselves when they load: OpenMP (Open3D), OpenBLAS, MKL.
LIBRARY_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
T = TypeVar("T")
R = TypeVar("R")


def thread_budget() -> int | None:
    """The job's thread budget from the environment, or None (every core)."""
    value = os.environ.get(THREADS_ENV, "").strip()
    if not value:
        return None
    if not value.isdigit() or int(value) < 1:
        raise InputError(f"environment {THREADS_ENV}={value!r}: expected a whole number ≥ 1")
    return int(value)


def held_to(requested: int) -> int:
    """`requested` threads (-1: every core) within the budget, if there is one."""
    budget = thread_budget()
    if budget is None:
        return requested
    return budget if requested < 1 else min(requested, budget)


def pool_size(requested: int = -1) -> int:
    """Threads for a pool: `requested` (-1: every core) within the budget."""
    workers = held_to(requested)
    return workers if workers >= 1 else os.cpu_count() or 1


def job_environment(threads: int | None) -> dict[str, str]:
    """Environment variables that hold a child process to `threads` (None: nothing)."""
    if threads is None:
        return {}
    return {THREADS_ENV: str(threads), **dict.fromkeys(LIBRARY_ENV, str(threads))}


def hold_libraries(*names: str) -> None:
    """Hold the thread pools of the named libraries ("cv2", "open3d", "drjit") within the
    budget, if there is one; pycolmap takes its threads from its options."""
    budget = thread_budget()
    if budget is None:
        return
    if "cv2" in names:
        import cv2

        cv2.setNumThreads(budget)
    if "open3d" in names:
        import open3d  # oneTBB: no environment variable holds it

        open3d.utility.set_max_threads(budget)
    if "drjit" in names:
        import drjit  # a frame is bitwise the same at any thread count

        drjit.set_thread_count(budget)


def ordered_map(fn: Callable[[T], R], items: Iterable[T], threads: int = -1) -> Iterator[R]:
    """fn of each item, in order, on a pool of `threads` threads (-1: every core, within
    the budget), a few items ahead at most. For work that releases the GIL (OpenCV, most
    of NumPy, image codecs)."""
    workers = pool_size(threads)
    with ThreadPoolExecutor(workers) as pool:
        pending: deque = deque()
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= 4 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
