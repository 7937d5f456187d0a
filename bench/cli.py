"""The `borebench` command line. Only this module prints, shows progress and sets up logging."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from formats.errors import BoreBenchError, InputError

from . import catalogue


def stage_overrides(items: list[str]) -> dict[str, dict]:
    from pipeline.runner import parse_changes

    return parse_changes(items)


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="BoreBench: synthetic in-pipe inspection datasets with exact truth, and their scores.",
)
# Piped output (logs, CI) keeps whole metric names instead of 80 columns of ellipses.
console = Console(width=None if sys.stdout.isatty() else 200)
err_console = Console(stderr=True)


@app.callback()
def _startup() -> None:
    """Every command: a step of a sweep goes down with the worker that started it."""
    from .sweep import die_with_parent

    die_with_parent()
    _terminate_as_interrupt()


def _terminate_as_interrupt() -> None:
    """SIGTERM ends a command as Ctrl-C does (run.json marked failed, a render's partial
    frames kept for the resume, a sweep's cluster closed), instead of the native stack
    dump of glog's handler, which pycolmap installs on import (so this runs after it)."""
    import signal
    import threading

    def interrupt(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f"{signal.Signals(signum).name}")

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)


# Errors a user can cause and fix: shown as one line, exit code 1.
KNOWN_ERRORS = (BoreBenchError,)


def _setup_logging(verbose: bool) -> None:
    import pycolmap

    # COLMAP logs every step to stderr through glog; only its errors unless -v.
    pycolmap.logging.minloglevel = 0 if verbose else 2
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(message)s",
        handlers=[RichHandler(console=err_console, show_path=False, show_time=False)],
    )
    _terminate_as_interrupt()


def _fail(exc: BaseException) -> None:
    err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


def _parse_resolution(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"expected WIDTHxHEIGHT such as 640x480, got {value!r}") from None
    return w, h


@app.command()
def render(
    scene: Annotated[
        str, typer.Argument(help="Preset name (see `borebench scenes`) or TOML file.")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Dataset folder to write.")],
    frames: Annotated[int | None, typer.Option(help="Render only the first N frames.")] = None,
    resolution: Annotated[
        str | None, typer.Option(help="Image size WIDTHxHEIGHT (the lens is kept).")
    ] = None,
    spp: Annotated[int | None, typer.Option(help="Samples per pixel.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of every random choice.")] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Change one field of the scene: FIELD.PATH=VALUE (VALUE as JSON, else "
            'text), e.g. --set wall.richness=0.2 --set "probe.motion.offset=2 mm"; '
            "repeatable.",
        ),
    ] = None,
    depth: Annotated[bool, typer.Option(help="Also write per-frame truth depth.")] = False,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing dataset.")] = False,
    variant: Annotated[
        str | None, typer.Option(help="Mitsuba variant (default: cuda_ad_rgb, else llvm_ad_rgb).")
    ] = None,
    verbose: Annotated[bool, typer.Option("-v", "--verbose", help="Log progress details.")] = False,
) -> None:
    """Render a scene into a dataset: observed video + calibration, and the exact truth."""
    _setup_logging(verbose)
    try:
        from sim.render import check_output, check_render, render_dataset
        from sim.spec import load_spec_source, parse_spec_changes

        spec, source = load_spec_source(
            scene,
            frames=frames,
            resolution=_parse_resolution(resolution),
            spp=spp,
            seed=seed,
            depth=depth or None,
            changes=parse_spec_changes(set_ or []),
        )
        check_output(out, overwrite)
        check_render(spec)  # before the progress bar: a refusal is one line
        with _progress() as bar:
            task = bar.add_task(f"rendering {spec.name}", total=None)
            result = render_dataset(
                spec,
                out,
                source=source,
                overwrite=overwrite,
                variant=variant,
                progress=lambda done, total: bar.update(task, completed=done, total=total),
            )
    except KNOWN_ERRORS as exc:
        _fail(exc)
    _print_dataset(result.path, result)


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("frames"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=err_console,
        transient=False,
    )


def _print_dataset(path: Path, result) -> None:
    from sim.summary import dataset_lines

    console.print(
        f"[bold]dataset[/] {path}  ({result.frames} frames, {result.variant}, "
        f"spec {result.spec_hash}, {result.render_seconds:.1f} s rendering)"
    )
    for line in dataset_lines(path):
        console.print(f"  {line}", highlight=False)


@app.command()
def scenes() -> None:
    """List the preset scenes, one line each."""
    try:
        from sim.spec import SCENES_DIR, load_spec
        from sim.summary import scene_line

        for path in sorted(SCENES_DIR.glob("*.toml"), key=lambda p: p.stem):
            console.print(scene_line(load_spec(path)), highlight=False, soft_wrap=True)
    except KNOWN_ERRORS as exc:
        _fail(exc)


@app.command()
def reconstruct(
    dataset: Annotated[Path, typer.Argument(help="A dataset, or a folder of observed files.")],
    method: Annotated[str, typer.Option(help="Method preset.")] = "videoscope-unwrap",
    out: Annotated[Path, typer.Option("-o", "--out", help="Run folder to write.")] = Path("run"),
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Change one key of a stage's conf: STAGE.KEY=VALUE (VALUE as JSON, else "
            "text), e.g. --set frames.per_second=10 for shaky or fast footage; repeatable.",
        ),
    ] = None,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Run a reconstruction method on a dataset's observed video (or real footage)."""
    _setup_logging(verbose)
    try:
        result = _reconstruct(dataset, method, out, stage_overrides(set_ or []))
    except KNOWN_ERRORS as exc:
        _fail(exc)
    if result.status != "complete":
        err_console.print(f"[bold red]run failed:[/] {result.reason}", soft_wrap=True)
        raise typer.Exit(code=1)


def _reconstruct(dataset: Path, method: str, out: Path, overrides: dict | None = None):
    from pipeline.runner import reconstruct as run_method

    with err_console.status(f"reconstructing with {method}"):
        result = run_method(dataset, method, out, overrides)
    total = result.timings.get("total", float("nan"))
    console.print(f"[bold]run[/] {out}  ({method}, {result.status}, {total:.1f} s)", soft_wrap=True)
    return result


@app.command()
def score(
    dataset: Annotated[Path, typer.Argument(help="The dataset (with truth/) the run came from.")],
    run: Annotated[
        Path | None, typer.Argument(help="The run folder to score (or give files below).")
    ] = None,
    floor: Annotated[
        bool,
        typer.Option(
            "--floor",
            help="Also unwrap and stitch the run's frames with the true poses and surface "
            "(into RUN/floor/) and report what the displacement metrics measure there.",
        ),
    ] = False,
    trajectory: Annotated[
        Path | None, typer.Option(help="Another tool's trajectory: TUM file or COLMAP model.")
    ] = None,
    cloud: Annotated[
        Path | None, typer.Option(help="Another tool's point cloud or mesh (PLY).")
    ] = None,
    panorama: Annotated[
        Path | None, typer.Option(help="Another tool's panorama PNG in our (s, θ) layout.")
    ] = None,
    panorama_json: Annotated[
        Path | None, typer.Option(help="Its json (default: beside the PNG, same stem).")
    ] = None,
    profiles: Annotated[
        Path | None,
        typer.Option(
            help="Another laser profiler's rings: a profiles.npz (docs/laser-profile.md), with "
            "the laser.json it triangulated with beside it if any."
        ),
    ] = None,
    camera: Annotated[
        Path | None,
        typer.Option(
            help="The camera.json the other tool used (COLMAP camera), scored against the "
            "true camera; a calibration.json beside it gives its reprojection RMS."
        ),
    ] = None,
    given_frames: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="How many frames the other tool was given (registered fraction; default: "
            "every frame of the video).",
        ),
    ] = None,
    metric_scale: Annotated[
        bool,
        typer.Option(
            "--metric-scale",
            help="The other tool's outputs are in metres (it scaled them); else they are "
            "brought to metres by the trajectory's Sim(3).",
        ),
    ] = False,
    method: Annotated[str, typer.Option(help="Name for the other tool's results.")] = "external",
    allow_failed: Annotated[
        bool,
        typer.Option(
            "--allow-failed",
            help="Score a RUN whose run.json is not 'complete' (failed or unfinished) "
            "anyway; refused by default.",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "-o", "--out", help="Write the other tool's scores here (and heatmaps beside them)."
        ),
    ] = None,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Score a run against the dataset's truth (writes RUN/scores.json and heatmaps), or
    files from any other tool (--trajectory/--cloud/--panorama); prints a table. Both go
    through the same scorer: the same content gives the same metrics."""
    _setup_logging(verbose)
    external = any(x is not None for x in (trajectory, cloud, panorama, profiles, camera))
    try:
        if run is not None and external:
            raise typer.BadParameter(
                "give a RUN folder or --trajectory/--cloud/--panorama/--profiles/--camera"
            )
        if run is not None:
            _score(dataset, run, floor, allow_failed)
            return
        from .score import score_files

        with err_console.status("scoring"):
            scores, scored, truth = score_files(
                dataset,
                trajectory=trajectory,
                cloud=cloud,
                panorama=panorama,
                panorama_json=panorama_json,
                profiles=profiles,
                camera=camera,
                given=given_frames,
                metric=metric_scale,
                method=method,
            )
        if out:
            _write_scores(out, scores, scored, truth)
        console.print(scores_table(scores))
    except KNOWN_ERRORS as exc:
        _fail(exc)


@app.command()
def export(
    dataset: Annotated[Path, typer.Argument(help="A dataset.")],
    fmt: Annotated[
        str,
        typer.Option(
            "--format",
            "-f",
            help="images (the video's frames), colmap (frames + the nominal camera as "
            "sparse/0/cameras.txt, camera 1), tum (the true trajectory).",
        ),
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder to write.")],
    stride: Annotated[int, typer.Option(help="Every N-th frame (images, colmap).")] = 1,
    overwrite: Annotated[bool, typer.Option(help="Replace a non-empty OUT.")] = False,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Write what other tools read from a dataset."""
    _setup_logging(verbose)
    try:
        from .export import export_dataset

        path = export_dataset(dataset, fmt, out, stride=stride, overwrite=overwrite)
    except KNOWN_ERRORS as exc:
        _fail(exc)
    console.print(f"[bold]export[/] {path}")


@app.command()
def repeat(
    dataset: Annotated[Path, typer.Argument(help="A dataset (or observed footage with truth).")],
    method: Annotated[str, typer.Option(help="Method to repeat.")] = "videoscope-unwrap",
    times: Annotated[int, typer.Option(help="How many runs (at least 2).")] = 3,
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for run-1…N, spread.json.")] = (
        Path("repeat")
    ),
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="STAGE.KEY=VALUE as for reconstruct; repeatable."),
    ] = None,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Run a method several times on one dataset and report each metric's run-to-run spread
    (OUT/spread.json; `borebench gate --spread` uses it)."""
    _setup_logging(verbose)
    try:
        from formats.files import read_json_object

        from .spread import repeat_method

        with err_console.status(f"repeating {method} {times} times"):
            path = repeat_method(dataset, method, times, out, set_ or [])
        data = read_json_object(path, "spread.json")
    except KNOWN_ERRORS as exc:
        _fail(exc)
    console.print(spread_table(data))
    console.print(f"[bold]spread[/] {path}")
    if data["failed"]:
        err_console.print(f"[bold red]{len(data['failed'])} repeat(s) failed[/]")
        raise typer.Exit(code=1)


def spread_table(data: dict):
    from rich.table import Table

    table = Table(title=f"{data['method']}: {data['scored']} of {data['repeats']} runs scored")
    for col in ("metric", "mean", "std", "range", "unit"):
        table.add_column(col, justify="left" if col in ("metric", "unit") else "right")
    for name, st in data["metrics"].items():
        unit = catalogue.info(name).unit if catalogue.is_known(name) else "1"
        shown = [catalogue.display(st[k], unit) for k in ("mean", "std", "range")]
        table.add_row(name, *(v for v, _ in shown), shown[0][1])
    return table


def _write_scores(path: Path, scores: dict, scored, truth) -> None:
    """scores.json and the heatmaps beside it."""
    from formats.files import write_json

    from .heatmaps import write_heatmaps

    write_json(path, scores)
    write_heatmaps(path.parent, truth, scored)


def _score(dataset: Path, run: Path, floor: bool = False, allow_failed: bool = False) -> dict:
    from formats.layout import RUN

    from .score import score_run

    with err_console.status("scoring"):
        scores, scored, truth = score_run(dataset, run, floor, allow_failed)
    if scores["status"] != "complete":
        err_console.print(f"[bold yellow]scored a {scores['status']} run:[/] {run}")
    _write_scores(run / RUN.scores, scores, scored, truth)
    console.print(scores_table(scores))
    return scores


def scores_table(scores: dict):
    from rich.table import Table

    table = Table(title=f"{scores['method']} on {Path(scores['dataset']).name}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    floors = any("truth_pose_floor_m" in m["params"] for m in scores["metrics"])
    if floors:
        table.add_column("truth-pose floor", justify="right")
    for m in scores["metrics"]:
        value, unit = catalogue.display(m["value"], m["unit"])
        row = [m["name"], value, unit]
        if floors and "truth_pose_floor_m" in m["params"]:
            row.append(catalogue.display(m["params"]["truth_pose_floor_m"], m["unit"])[0])
        table.add_row(*row)
    return table


@app.command()
def run(
    scene: Annotated[str, typer.Argument(help="Preset name or scene TOML.")],
    method: Annotated[str, typer.Option(help="Method preset.")] = "videoscope-unwrap",
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for dataset/ and run/.")] = Path(
        "out"
    ),
    frames: Annotated[int | None, typer.Option(help="Render only the first N frames.")] = None,
    spp: Annotated[int | None, typer.Option(help="Samples per pixel.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of every random choice.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Render the dataset again.")] = False,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Render a scene, reconstruct it and score the result: OUT/dataset, OUT/run."""
    _setup_logging(verbose)
    try:
        from sim.render import check_render, render_dataset
        from sim.spec import load_spec_source

        spec, source = load_spec_source(scene, frames=frames, spp=spp, seed=seed)
        dataset = out / "dataset"
        if overwrite or not (dataset / "metadata.json").is_file():
            check_render(spec)
            with _progress() as bar:
                task = bar.add_task(f"rendering {spec.name}", total=None)
                render_dataset(
                    spec,
                    dataset,
                    source=source,
                    overwrite=True,
                    progress=lambda d, t: bar.update(task, completed=d, total=t),
                )
        result = _reconstruct(dataset, method, out / "run")
        _score(dataset, out / "run", allow_failed=True)  # a failure is reported below
    except KNOWN_ERRORS as exc:
        _fail(exc)
    if result.status != "complete":
        err_console.print(f"[bold red]run failed:[/] {result.reason}", soft_wrap=True)
        raise typer.Exit(code=1)


@app.command("check-real")
def check_real(
    folder: Annotated[
        Path,
        typer.Argument(help="Real images with known cameras: a Middlebury folder (*_par.txt)."),
    ],
    method: Annotated[str, typer.Option(help="Method whose SfM step runs.")] = "classic",
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for the SfM output and check.json.")
    ] = Path("check-real"),
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Change one key of the SfM stage's conf: STAGE.KEY=VALUE."),
    ] = None,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Check a method's SfM on real images with known cameras: it runs the method's SfM
    step alone (every pair matched, the set's camera as a PINHOLE) and scores the cameras
    it registered: registered fraction, centre RMSE after Sim(3), rotation error;
    OUT/check.json (metres, radians)."""
    _setup_logging(verbose)
    try:
        from .real import check_real as run_check

        with err_console.status(f"check-real: {method} on {folder}"):
            result = run_check(folder, method, out, stage_overrides(set_ or []))
    except KNOWN_ERRORS as exc:
        _fail(exc)
    console.print(check_table(result))
    console.print(f"[bold]check[/] {out / 'check.json'}", soft_wrap=True)


def check_table(result: dict):
    """check-real's result in mm and degrees."""
    import math

    from rich.table import Table

    def mm(v):
        return "-" if v is None else f"{1000 * v:.3f}"

    def deg(v):
        return "-" if v is None else f"{math.degrees(v):.3f}"

    table = Table(
        title=f"{result['method']} ({result['stage']}: {result['preset']}) on "
        f"{Path(result['folder']).name}"
    )
    for col in (
        "registered",
        "centre RMSE mm",
        "centre max mm",
        "rot. median °",
        "rot. max °",
        "time s",
    ):
        table.add_column(col, justify="right")
    table.add_row(
        f"{result['registered']}/{result['images']}",
        mm(result["centre_rmse_m"]),
        mm(result["centre_max_m"]),
        deg(result["rotation_error_median_rad"]),
        deg(result["rotation_error_max_rad"]),
        f"{result['time_s']:.1f}",
    )
    return table


# --------------------------------------------------------------------------- sweeps


@app.command()
def sweep(
    matrix: Annotated[Path, typer.Argument(help="Matrix TOML: scenes × methods × seeds.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Sweep folder.")] = Path("sweep"),
    history: Annotated[
        Path | None, typer.Option(help="Results history (SQLite); default OUT/results.sqlite.")
    ] = None,
    name: Annotated[
        str | None,
        typer.Option(help="Sweep name in the history (default: the matrix's; e.g. nightly-DATE)."),
    ] = None,
    workers: Annotated[int, typer.Option(help="Jobs at once on the local pool.")] = 1,
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address, e.g. tcp://HOST:8786.")
    ] = None,
    dask_workers: Annotated[
        int | None, typer.Option(help="Start a local Dask cluster of N workers.")
    ] = None,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Run a sweep: render (or reuse), reconstruct and score every job; a re-run skips the
    jobs done. Exit 1 when any job failed."""
    _setup_logging(verbose)
    try:
        from .sweep import load_matrix, run_sweep

        spec = load_matrix(matrix)
        if name:
            spec = spec.model_copy(update={"name": name})
        with Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[state]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=err_console,
        ) as bar:
            task = bar.add_task(f"sweep {spec.name}", total=None, state="")

            def show(p) -> None:
                state = f"failed {p.failed} · running {p.running} · skipped {p.skipped}"
                bar.update(
                    task, total=p.total, completed=p.skipped + p.done + p.failed, state=state
                )

            result = run_sweep(
                spec, out, history, workers, scheduler, dask_workers, on_progress=show
            )
            show(result)
    except KNOWN_ERRORS as exc:
        _fail(exc)
    console.print(
        f"sweep {spec.name}: {result.done} complete, {result.failed} failed, "
        f"{result.skipped} done before; history {history or out / 'results.sqlite'}"
    )
    if result.failed:
        raise typer.Exit(code=1)


def _sweep_id(hist, name: str | None, db: Path) -> int:
    from .history import HistoryError

    found = hist.find_sweep(name) if name else hist.last_sweep()
    if found is None:
        raise HistoryError(f"{db}: no sweep {name!r}" if name else f"{db}: no sweep recorded")
    return found


def _rows_of(hist, sweep_id: int) -> list[dict]:
    """Metric rows of a sweep, with one bare row for a job that has no metric (failed)."""
    rows = hist.metrics(sweep_id)
    seen = {(r["scene"], r["method"], r["seed"]) for r in rows}
    for job in hist.jobs(sweep_id):
        if (job["scene"], job["method"], job["seed"]) not in seen:
            rows.append({**job, "name": None, "value": None})
    return rows


@app.command()
def history(
    db: Annotated[Path, typer.Argument(help="Results history (SQLite).")],
    sweep_name: Annotated[
        str | None, typer.Option("--sweep", help="A sweep by name (default: the last).")
    ] = None,
    metric: Annotated[
        str | None, typer.Option(help="Show this metric over time instead of one sweep.")
    ] = None,
    scene: Annotated[str | None, typer.Option(help="With --metric: only this scene.")] = None,
    method: Annotated[str | None, typer.Option(help="With --metric: only this method.")] = None,
    export: Annotated[
        Path | None, typer.Option(help="Write the sweep's metrics to FILE (.csv or .json).")
    ] = None,
) -> None:
    """Query the results history: the last (or a named) sweep as a table, a metric over
    time, or an export to CSV/JSON."""
    from rich.table import Table

    try:
        from .gates import is_known_metric
        from .history import History

        if not db.is_file():
            raise InputError(f"{db}: no results history here")
        if export is not None and not export.parent.is_dir():
            raise InputError(f"--export {export}: folder {export.parent} does not exist")
        with History(db, create=False) as hist:
            if metric:
                if not is_known_metric(metric) and not hist.metric_over_time(metric, None, None):
                    raise InputError(
                        f"--metric {metric}: no such metric in {db} nor in the catalogue "
                        "(docs/metrics.md)"
                    )
                table = Table(title=f"{metric} over time")
                for col in ("sweep", "started", "scene", "method", "seed", "commit", "value"):
                    table.add_column(col)
                for r in hist.metric_over_time(metric, scene, method):
                    value = "-" if r["value"] is None else f"{r['value']:.6g}"
                    commit = (r["git_commit"] or "")[:10]
                    table.add_row(
                        str(r["sweep"]),
                        r["started"],
                        r["scene"],
                        r["method"],
                        str(r["seed"]),
                        commit,
                        value,
                    )
                console.print(table)
                return
            sid = _sweep_id(hist, sweep_name, db)
            if export:
                fmt = export.suffix.lstrip(".").lower()
                console.print(f"wrote {hist.export(sid, export, fmt)}")
                return
            table = Table(title=f"sweep {hist.sweep_name(sid)}")
            for col in ("scene", "method", "seed", "status", "metric", "value", "unit"):
                table.add_column(col)
            for r in _rows_of(hist, sid):
                value, unit = (
                    ("", "") if r["name"] is None else catalogue.display(r["value"], r["unit"])
                )
                status = r.get("status") or ""
                if status == "failed" and r.get("reason"):
                    status = f"failed: {r['reason']}"
                table.add_row(
                    r["scene"], r["method"], str(r["seed"]), status, r["name"] or "", value, unit
                )
            console.print(table)
    except KNOWN_ERRORS as exc:
        _fail(exc)


@app.command()
def gate(
    db: Annotated[Path, typer.Argument(help="Results history (SQLite).")],
    sweep_name: Annotated[
        str | None, typer.Option("--sweep", help="A sweep by name (default: the last).")
    ] = None,
    gates: Annotated[Path, typer.Option(help="Absolute and relative rules.")] = Path(
        __file__
    ).with_name("gates.toml"),
    baseline: Annotated[
        Path | None, typer.Option(help="Baseline JSON for the relative rules.")
    ] = None,
    junit: Annotated[Path | None, typer.Option(help="Also write JUnit XML here.")] = None,
    update_baseline: Annotated[
        bool, typer.Option(help="Write this sweep's results as the new --baseline.")
    ] = False,
    spread: Annotated[
        list[Path] | None,
        typer.Option(
            help="spread.json of `borebench repeat` (repeatable): a relative rule allows at "
            "least that metric's run-to-run range for that scene and method."
        ),
    ] = None,
) -> None:
    """Check a sweep against gates: a table of what passed and failed; exit 1 on any
    failure. With --update-baseline, write the sweep as the new baseline instead."""
    from rich.table import Table

    try:
        from .gates import (
            evaluate,
            load_gates,
            outcome_table_rows,
            read_baseline,
            write_baseline,
            write_junit,
        )
        from .history import History

        if not db.is_file():
            raise InputError(f"{db}: no results history here")
        with History(db, create=False) as hist:
            rows = _rows_of(hist, _sweep_id(hist, sweep_name, db))
        if not rows:
            raise InputError(f"{db}: the sweep has no results to gate")
        if update_baseline:
            if baseline is None:
                raise typer.BadParameter("--update-baseline needs --baseline FILE")
            console.print(f"wrote baseline {write_baseline(rows, baseline)}")
            return
        absolute, relative = load_gates(gates)
        base = read_baseline(baseline) if baseline else None
        from .spread import read_spreads

        outcomes = evaluate(rows, absolute, relative, base, read_spreads(spread or []))
        if junit:
            write_junit(outcomes, junit)
    except KNOWN_ERRORS as exc:
        _fail(exc)
    table = Table(title=f"gates {gates.name}")
    for col in ("scene", "method", "seed", "metric", "value", "reference", "verdict", "reason"):
        table.add_column(col)
    for row in outcome_table_rows(outcomes):
        table.add_row(*row)
    console.print(table)
    failed = sum(not o.passed for o in outcomes)
    console.print(f"{len(outcomes) - failed} passed, {failed} failed")
    if not outcomes:
        err_console.print(f"no rule of {gates} applies to any job of this sweep", soft_wrap=True)
    if failed:
        raise typer.Exit(code=1)


@app.command()
def report(
    db: Annotated[Path, typer.Argument(help="Results history (SQLite).")],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for index.html and img/.")
    ] = Path("report"),
    sweep_name: Annotated[
        str | None, typer.Option("--sweep", help="A sweep by name (default: the last).")
    ] = None,
) -> None:
    """A static HTML page of a sweep: metrics per scene and method in mm, trends over the
    history, panoramas beside the truth atlas with their error heatmaps, failed jobs."""
    try:
        from .report import build_report

        with err_console.status("building the report"):
            index = build_report(db, out, sweep=sweep_name)
    except KNOWN_ERRORS as exc:
        _fail(exc)
    console.print(f"[bold]report[/] {index}")


def main() -> None:  # pragma: no cover - console entry point for `python -m bench.cli`
    sys.exit(app())


if __name__ == "__main__":  # pragma: no cover
    main()
