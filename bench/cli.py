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

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="BoreBench: synthetic in-pipe inspection datasets with exact truth, and their scores.",
)
console = Console()
err_console = Console(stderr=True)


def _known_errors() -> tuple[type[BaseException], ...]:
    """Errors a user can cause and fix: shown as one line, exit code 1."""
    from pipeline.fileio import InputError
    from sim.render import DatasetExistsError
    from sim.spec import SpecError
    from sim.variant import VariantError

    from .truth import ScoreError

    return (SpecError, DatasetExistsError, VariantError, InputError, ScoreError, FileNotFoundError)


def _setup_logging(verbose: bool) -> None:
    import pycolmap

    # COLMAP logs every step to stderr through glog; only its errors unless -v.
    pycolmap.logging.minloglevel = 0 if verbose else 2
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(message)s",
        handlers=[RichHandler(console=err_console, show_path=False, show_time=False)],
    )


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
        from sim.render import check_output, render_dataset
        from sim.spec import load_spec_source

        spec, source = load_spec_source(
            scene,
            frames=frames,
            resolution=_parse_resolution(resolution),
            spp=spp,
            seed=seed,
            depth=depth or None,
        )
        check_output(out, overwrite)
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
    except _known_errors() as exc:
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

        for path in sorted(SCENES_DIR.glob("*.toml")):
            console.print(scene_line(load_spec(path)), highlight=False, soft_wrap=True)
    except _known_errors() as exc:
        _fail(exc)


@app.command()
def reconstruct(
    dataset: Annotated[Path, typer.Argument(help="A dataset, or a folder of observed files.")],
    method: Annotated[str, typer.Option(help="Method preset.")] = "videoscope-unwrap",
    out: Annotated[Path, typer.Option("-o", "--out", help="Run folder to write.")] = Path("run"),
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Run a reconstruction method on a dataset's observed video (or real footage)."""
    _setup_logging(verbose)
    try:
        result = _reconstruct(dataset, method, out)
    except _known_errors() as exc:
        _fail(exc)
    if result.status != "complete":
        err_console.print(f"[bold red]run failed:[/] {result.reason}", soft_wrap=True)
        raise typer.Exit(code=1)


def _reconstruct(dataset: Path, method: str, out: Path):
    from pipeline.runner import reconstruct as run_method

    with err_console.status(f"reconstructing with {method}"):
        result = run_method(dataset, method, out)
    total = result.timings.get("total", float("nan"))
    console.print(f"[bold]run[/] {out}  ({method}, {result.status}, {total:.1f} s)", soft_wrap=True)
    return result


@app.command()
def score(
    dataset: Annotated[Path, typer.Argument(help="The dataset (with truth/) the run came from.")],
    run: Annotated[Path, typer.Argument(help="The run folder to score.")],
    floor: Annotated[
        bool,
        typer.Option(
            "--floor",
            help="Also unwrap and stitch the run's frames with the true poses and surface "
            "(into RUN/floor/) and report what the displacement metrics measure there.",
        ),
    ] = False,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Score a run against the dataset's truth; writes RUN/scores.json and prints a table."""
    _setup_logging(verbose)
    try:
        _score(dataset, run, floor)
    except _known_errors() as exc:
        _fail(exc)


def _score(dataset: Path, run: Path, floor: bool = False) -> dict:
    from .score import score_run, write_scores

    with err_console.status("scoring"):
        scores = score_run(dataset, run, floor)
    write_scores(run / "scores.json", scores)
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
        value, unit = display(m["value"], m["unit"])
        row = [m["name"], value, unit]
        if floors and "truth_pose_floor_m" in m["params"]:
            row.append(display(m["params"]["truth_pose_floor_m"], m["unit"])[0])
        table.add_row(*row)
    return table


def display(value: float, unit: str) -> tuple[str, str]:
    """Values as people read them: millimetres, mm², degrees, MB."""
    scale, shown = {
        "m": (1e3, "mm"),
        "m^2": (1e6, "mm²"),
        "rad": (57.29577951308232, "deg"),
        "B": (1e-6, "MB"),
        "m/m": (1e3, "mm/m"),
    }.get(unit, (1.0, unit))
    return f"{value * scale:.4g}", shown


@app.command()
def run(
    scene: Annotated[str, typer.Argument(help="Preset name or scene TOML.")],
    method: Annotated[str, typer.Option(help="Method preset.")] = "videoscope-unwrap",
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for dataset/ and run/.")] = Path(
        "out"
    ),
    frames: Annotated[int | None, typer.Option(help="Render only the first N frames.")] = None,
    spp: Annotated[int | None, typer.Option(help="Samples per pixel.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Render the dataset again.")] = False,
    verbose: Annotated[bool, typer.Option("-v", "--verbose")] = False,
) -> None:
    """Render a scene, reconstruct it and score the result: OUT/dataset, OUT/run."""
    _setup_logging(verbose)
    try:
        from sim.render import render_dataset
        from sim.spec import load_spec_source

        spec, source = load_spec_source(scene, frames=frames, spp=spp)
        dataset = out / "dataset"
        if overwrite or not (dataset / "metadata.json").is_file():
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
        _score(dataset, out / "run")
    except _known_errors() as exc:
        _fail(exc)
    if result.status != "complete":
        err_console.print(f"[bold red]run failed:[/] {result.reason}", soft_wrap=True)
        raise typer.Exit(code=1)


def main() -> None:  # pragma: no cover - console entry point for `python -m bench.cli`
    sys.exit(app())


if __name__ == "__main__":  # pragma: no cover
    main()
