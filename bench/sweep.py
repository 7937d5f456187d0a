"""Sweeps: scenes × methods × seeds, each job rendered (or taken from the dataset cache
by spec hash), reconstructed and scored, its outcome written to the results history.

A job runs the three steps as `borebench` subprocesses with a deadline, so a crash in a
native library, a hang or an exhausted memory takes down that job only. Jobs run on a
local pool of threads that wait on those subprocesses (default), or on a Dask
distributed cluster (one given by its scheduler address, or a local one started here).
The main process records each result as it arrives, so what finished stays recorded
when a worker is lost, and a re-run of the same sweep skips the jobs done.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from formats.errors import BoreBenchError
from formats.layout import RUN
from formats.names import folder_name
from formats.threads import job_environment
from formats.versions import git_commit

log = logging.getLogger(__name__)

BOREBENCH = Path(sys.executable).with_name("borebench")
DIE_WITH_PARENT = "BOREBENCH_DIE_WITH_PARENT"  # the parent's pid, for the CLI


class SweepError(BoreBenchError):
    """A matrix or sweep set-up that cannot run; one line naming the file or address."""


# --------------------------------------------------------------------------- matrix


class RenderOverrides(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frames: int | None = Field(None, gt=0)
    resolution: str | None = Field(None, pattern=r"^\d+x\d+$")
    spp: int | None = Field(None, gt=0)


class Factor(BaseModel):
    """One factor of a difficulty sweep: a scene field and the levels it takes, one at a
    time, the rest of the scene as it is (`borebench render --set FIELD=LEVEL`)."""

    model_config = ConfigDict(extra="forbid")
    field: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*$")
    levels: list[float | int | str] = Field(min_length=1)


class Matrix(BaseModel):
    """A sweep: every scene × method × seed, with render overrides for all of them; with
    `factors`, every scene at every level of each factor instead (a difficulty sweep)."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1)
    scenes: list[str] = Field(min_length=1)
    methods: list[str] = Field(min_length=1)
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    render: RenderOverrides = Field(default_factory=RenderOverrides)
    # scene → ["STAGE.KEY=VALUE", …]: stage conf changes for that scene's reconstructions,
    # as `borebench reconstruct --set` takes them (e.g. denser frames of a shaky video).
    set: dict[str, list[str]] = Field(default_factory=dict)
    timeout_s: float = Field(3600.0, gt=0)
    retries: int = Field(1, ge=0)
    # Threads each job's steps may use (formats.threads), e.g. 1 with as many workers as
    # cores; default: every core.
    job_threads: int | None = Field(None, ge=1)
    factors: list[Factor] = Field(default_factory=list)


def load_matrix(path: Path) -> Matrix:
    """Read and check a matrix TOML: unknown keys, scenes or methods name the field."""
    from pipeline.methods import METHODS
    from sim.spec import SpecError, format_validation_error, resolve_scene_path

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SweepError(f"{path}: no such matrix file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None
    try:
        matrix = Matrix.model_validate(data)
    except ValidationError as err:
        raise SweepError(format_validation_error(str(path), err)) from None
    for i, scene in enumerate(matrix.scenes):
        try:
            resolve_scene_path(scene)
        except SpecError as exc:
            raise SweepError(f"{path}: scenes[{i}]: {exc}") from None
    for i, method in enumerate(matrix.methods):
        if method not in METHODS:
            raise SweepError(
                f"{path}: methods[{i}]: unknown method {method!r} (methods: "
                f"{', '.join(sorted(METHODS))})"
            )
    for scene, items in matrix.set.items():
        if scene not in matrix.scenes:
            raise SweepError(f"{path}: set.{scene}: not one of the matrix's scenes")
        check_changes(path, scene, items, matrix.methods)
    check_factors(path, matrix)
    return matrix


def check_factors(path: Path, matrix: Matrix) -> None:
    """Every level of every factor makes a valid scene of every scene, checked now rather
    than after the renders before it."""
    from sim.spec import SpecError, load_spec

    for i, factor in enumerate(matrix.factors):
        for level in factor.levels:
            for scene in matrix.scenes:
                try:
                    load_spec(scene, changes={factor.field: level})
                except SpecError as exc:
                    raise SweepError(
                        f"{path}: factors[{i}] ({factor.field} = {level!r}) on {scene}: {exc}"
                    ) from None


def check_changes(path: Path, scene: str, items: list[str], methods: list[str]) -> None:
    """A scene's `set` entries, checked now against every method of the matrix (as each
    job's reconstruct will apply them) rather than after its render."""
    from formats.errors import InputError
    from pipeline.runner import parse_changes, plan

    try:
        changes = parse_changes(items)
        for method in methods:
            plan(method, changes)
    except InputError as exc:
        raise SweepError(f"{path}: set.{scene}: {exc}") from None


@dataclass(frozen=True)
class Job:
    scene: str
    method: str
    seed: int
    render: dict[str, Any] = field(default_factory=dict)
    timeout_s: float = 3600.0
    set: tuple[str, ...] = ()
    threads: int | None = None
    changes: tuple[tuple[str, float | int | str], ...] = ()  # scene fields: a factor's level

    @property
    def label(self) -> str:
        """The scene as rendered: its name, and the factor level where there is one
        (`tiny@wall.richness=0.2`; the history's scene column)."""
        levels = ",".join(f"{path}={level}" for path, level in self.changes)
        return f"{self.scene}@{levels}" if levels else self.scene

    @property
    def key(self) -> str:
        return f"{self.label}/{self.method}/seed{self.seed}"


def expand(matrix: Matrix) -> list[Job]:
    render = matrix.render.model_dump(exclude_none=True)
    levels = [((f.field, level),) for f in matrix.factors for level in f.levels] or [()]
    return [
        Job(
            scene,
            method,
            seed,
            render,
            matrix.timeout_s,
            tuple(matrix.set.get(scene, [])),
            matrix.job_threads,
            changes,
        )
        for scene in matrix.scenes
        for changes in levels
        for method in matrix.methods
        for seed in matrix.seeds
    ]


# --------------------------------------------------------------------------- one job


def die_with_parent() -> None:
    """In a step started by a sweep: be killed when the process that started it dies.

    Linux only (prctl PR_SET_PDEATHSIG); if the parent is already gone, exit now."""
    import ctypes
    import signal

    want = os.environ.get(DIE_WITH_PARENT)
    if not want or not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)
    except OSError:
        return
    if str(os.getppid()) != want:
        os._exit(1)


def _step(
    args: list[str], deadline: float, log_file: Path, threads: int | None = None
) -> tuple[bool, str, bool]:
    """Run `borebench ARGS` until the deadline; (ok, reason, killed by a signal)."""
    remaining = deadline - time.monotonic()
    if remaining <= 0:
        return False, "timed out", False
    with open(log_file, "ab") as out:
        # The step must not outlive the worker that started it (a killed Dask worker); the
        # CLI arranges that itself (no preexec_fn: forking a threaded process for Python
        # code can deadlock the child).
        env = {**os.environ, **job_environment(threads), DIE_WITH_PARENT: str(os.getpid())}
        proc = subprocess.Popen(
            [str(BOREBENCH), *args], stdout=out, stderr=subprocess.STDOUT, env=env
        )
        try:
            rc = proc.wait(timeout=remaining)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return False, f"timed out after {args[0]} ran past the job's deadline", False
    if rc == 0:
        return True, "", False
    lines = [x for x in log_file.read_text(errors="replace").splitlines() if x.strip()]
    last = lines[-1].strip() if lines else ""
    if rc < 0:
        return False, f"{args[0]} killed by signal {-rc}", True
    return False, f"{args[0]} failed (exit {rc}): {last[:300]}", False


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock file: two jobs of one dataset must not render it twice."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def dataset_dir(cache: Path, job: Job) -> tuple[Path, str, str]:
    """The cached dataset of a job's scene, seed and overrides, by spec hash; the hash and
    the scene's name."""
    from sim.spec import load_spec

    res = job.render.get("resolution")
    spec = load_spec(
        job.scene,
        seed=job.seed,
        frames=job.render.get("frames"),
        spp=job.render.get("spp"),
        resolution=tuple(int(v) for v in res.split("x")) if res else None,
        changes=dict(job.changes),
    )
    digest = spec.spec_hash()
    name = folder_name(spec.name)  # a scene's name is free text, never a path
    return cache / f"{name}-{digest}", digest, name


def _render_args(job: Job, out: Path) -> list[str]:
    args = ["render", job.scene, "-o", str(out), "--seed", str(job.seed)]
    for key in ("frames", "spp", "resolution"):
        if key in job.render:
            args += [f"--{key}", str(job.render[key])]
    for path, level in job.changes:
        args += ["--set", f"{path}={json.dumps(level)}"]
    return args


def reconstruct_args(job: Job, dataset: Path, run: Path) -> list[str]:
    """`borebench reconstruct` arguments of a job, with its scene's stage changes."""
    changes = [arg for item in job.set for arg in ("--set", item)]
    return ["reconstruct", str(dataset), "--method", job.method, "-o", str(run), *changes]


def run_job(job: Job, sweep_dir: str) -> dict[str, Any]:
    """Render (or reuse), reconstruct and score one job; never raises for a job's own
    failure: the record says status and reason. Returns {"job": record, "scores": …}."""
    root = Path(sweep_dir)
    deadline = time.monotonic() + job.timeout_s
    started = time.time()
    dataset, digest, name = dataset_dir(root / "datasets", job)
    run = root / "runs" / f"{name}-{digest[:8]}" / job.method / f"seed{job.seed}"
    run.mkdir(parents=True, exist_ok=True)
    log_file = run / "job.log"
    record: dict[str, Any] = {
        "key": job.key,
        "scene": job.label,
        "method": job.method,
        "seed": job.seed,
        "spec_hash": digest,
        "dataset_dir": str(dataset),
        "run_dir": str(run),
        "host": socket.gethostname(),
        "started": _iso(started),
    }
    ok, reason, killed = True, "", False
    with _locked(root / "datasets" / f".{dataset.name}.lock"):
        if not (dataset / "metadata.json").is_file():
            ok, reason, killed = _step(_render_args(job, dataset), deadline, log_file, job.threads)
    scores = None
    # Two sweeps on one folder share run folders: one job at a time in each.
    with _locked(run.parent / f".{run.name}.lock"):
        if ok:
            ok, reason, killed = _step(
                reconstruct_args(job, dataset, run), deadline, log_file, job.threads
            )
        if ok:
            ok, reason, killed = _step(
                ["score", str(dataset), str(run)], deadline, log_file, job.threads
            )
            if ok:
                scores = json.loads((run / RUN.scores).read_text())
        run_json = _read_json(run / RUN.run)
    if ok and run_json.get("status") != "complete":
        ok, reason = False, f"run {run_json.get('status')}: {run_json.get('reason')}"
    record.update(
        status="complete" if ok else "failed",
        reason=reason or None,
        lost=killed,  # killed by a signal: may succeed when tried again
        conf_hash=run_json.get("conf_hash"),
        versions=run_json.get("versions"),
        timings={**run_json.get("timings_s", {}), "job": time.time() - started},
        finished=_iso(time.time()),
    )
    return {"job": record, "scores": scores}


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


# --------------------------------------------------------------------------- sweeps


@dataclass
class Progress:
    total: int
    skipped: int = 0
    done: int = 0
    failed: int = 0
    running: int = 0


def run_sweep(
    matrix: Matrix,
    out: Path,
    history_path: Path | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    on_progress: Callable[[Progress], None] | None = None,
) -> Progress:
    """Run every job of the matrix not finished in an earlier run of the same sweep."""
    from .history import History

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    commit = git_commit()
    with History(history_path or out / "results.sqlite") as history:
        sweep_id = history.start_sweep(
            matrix.name, matrix.model_dump(), git_commit=commit, host=socket.gethostname()
        )
        done = history.finished_keys(sweep_id)
        every = expand(matrix)
        jobs = [j for j in every if j.key not in done]
        progress = Progress(total=len(every), skipped=len(every) - len(jobs))
        log.info("sweep %s: %d jobs, %d done already", matrix.name, progress.total, len(done))

        def record(result: dict[str, Any], attempts: int) -> None:
            result["job"].update(git_commit=commit, attempts=attempts)
            history.record_job(sweep_id, result["job"], result["scores"])
            failed = result["job"]["status"] != "complete"
            progress.failed += failed
            progress.done += not failed
            if failed:
                log.warning("sweep: %s failed: %s", result["job"]["key"], result["job"]["reason"])
            if on_progress:
                on_progress(progress)

        if jobs and (scheduler or dask_workers):
            _run_dask(jobs, out, matrix.retries, scheduler, dask_workers, record, progress)
        elif jobs:
            _run_local(jobs, out, matrix.retries, workers, record, progress)
    return progress


def _retryable(result: dict[str, Any]) -> bool:
    """A lost process (killed, out of memory) may succeed again; a method's own failure
    or a timeout would only repeat."""
    return result["job"]["status"] == "failed" and bool(result["job"].get("lost"))


def _failed_record(job: Job, reason: str) -> dict[str, Any]:
    return {
        "job": {
            "key": job.key,
            "scene": job.label,
            "method": job.method,
            "seed": job.seed,
            "status": "failed",
            "reason": reason,
        },
        "scores": None,
    }


def _run_local(jobs, out: Path, retries: int, workers: int, record, progress) -> None:
    attempts = {j.key: 0 for j in jobs}
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        pending = {}

        def submit(job: Job) -> None:
            attempts[job.key] += 1
            pending[pool.submit(run_job, job, str(out))] = job

        for job in jobs:
            submit(job)
        progress.running = min(len(pending), max(1, workers))
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                job = pending.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:  # a bug in the harness itself: keep going
                    result = _failed_record(job, f"{type(exc).__name__}: {exc}")
                if _retryable(result) and attempts[job.key] <= retries:
                    submit(job)
                    continue
                record(result, attempts[job.key])
            progress.running = min(len(pending), max(1, workers))


def _run_dask(jobs, out: Path, retries, scheduler, dask_workers, record, progress) -> None:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="5s")
        else:
            cluster = LocalCluster(
                n_workers=dask_workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            client = Client(cluster)
    except OSError as exc:
        raise SweepError(f"{scheduler}: no Dask scheduler reachable ({exc})") from None
    try:
        # Dask reruns a task whose worker was lost; `retries` covers the task raising.
        futures = {
            client.submit(
                run_job, job, str(out), key=f"job-{job.key}", pure=False, retries=retries
            ): job
            for job in jobs
        }
        progress.running = len(futures)
        for fut in as_completed(futures):
            job = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:  # KilledWorker after repeated losses, or a harness bug
                result = _failed_record(job, f"{type(exc).__name__}: {exc}")
            progress.running -= 1
            record(result, 1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
