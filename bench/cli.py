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
    from sim.render import DatasetExistsError
    from sim.spec import SpecError
    from sim.variant import VariantError

    return (SpecError, DatasetExistsError, VariantError, FileNotFoundError)


def _setup_logging(verbose: bool) -> None:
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


def main() -> None:  # pragma: no cover - console entry point for `python -m bench.cli`
    sys.exit(app())


if __name__ == "__main__":  # pragma: no cover
    main()
