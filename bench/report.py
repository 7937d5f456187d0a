"""A static HTML report of one benchmark sweep, built from the results history.

The page is rendered by the jinja2 templates in bench/templates/ (autoescaped) and is
self-contained: inline CSS, a few lines of inline script, the trend plots as inline SVG drawn
by matplotlib, no external resources. It sits next to an img/ folder of thumbnails, so it
opens from a file system or any static file server. Jobs' folders are linked by relative
hrefs: the report keeps working when the sweep folder and the report move together. Which
metrics make the table and the trends, their units and how values are shown all come from
bench.catalogue. docs/report.md describes the page.
"""

from __future__ import annotations

import io
import logging
import os
import re
import statistics
import urllib.parse
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import jinja2
import matplotlib
import numpy as np
from markupsafe import Markup
from matplotlib.figure import Figure

from formats.errors import BoreBenchError
from formats.files import write_bytes, write_text

from . import catalogue
from .history import History

log = logging.getLogger(__name__)

THUMB_S_PX = 800  # the longest a thumbnail may be along s (its width once rotated)
JPEG_QUALITY = 85
LEGEND_CHARS = 28  # longer series labels are shortened in the legend (full text on hover)
SWEEP_CHARS = 18  # the same for sweep names under the x axis
MAX_SWEEP_TICKS = 10

SVG_NS = "http://www.w3.org/2000/svg"
XLINK_NS = "http://www.w3.org/1999/xlink"
# Serialise the plots with the default SVG namespace and an xlink: prefix, as browsers expect
# of inline SVG (ElementTree would otherwise invent ns0:/ns1:).
ET.register_namespace("", SVG_NS)
ET.register_namespace("xlink", XLINK_NS)

# matplotlib settings of the trend plots. Text stays text (fonttype none: the browser draws
# it, a test can read it, the file stays small); "$" in a scene name is a dollar, not
# mathtext; ids in the SVG are derived from a salt set per plot, so two inline plots never
# share an id and a rebuild gives the same file.
PLOT_RC: dict[str, Any] = {
    "svg.fonttype": "none",
    "text.parse_math": False,
    "font.size": 9,
    # The font matplotlib measures text with; the one name (not its long fallback list)
    # in every <text> keeps each plot about 15 % smaller.
    "font.sans-serif": ["DejaVu Sans"],
    "axes.formatter.useoffset": False,  # "+1.2e3" offsets confuse readers of a trend
    "axes.grid": True,
    "grid.color": "#e4e4e4",
}
LINE_STYLES = ("-", "--", ":", "-.")  # after the 10 colours of the cycle, the next style


class ReportError(BoreBenchError):
    """A report that cannot be built as asked (e.g. an unknown sweep)."""


@dataclass(frozen=True)
class SweepInfo:
    """The header of one sweep."""

    name: str
    started: str
    git_commit: str | None
    host: str | None


class Point(NamedTuple):
    """One point of a trend: the sweep's position on the x axis, the shown value, a tooltip."""

    x: int
    y: float
    tip: str


class Trend(NamedTuple):
    """One trend plot as the page shows it."""

    name: str
    meaning: str
    caption: str
    svg: Markup


class Thumb(NamedTuple):
    """A thumbnail written under img/."""

    name: str
    width: int
    height: int


class Cell(NamedTuple):
    """One image slot of a job's figure; `image` None shows a placeholder naming `source`."""

    label: str
    source: str
    image: Thumb | None


# --------------------------------------------------------------------------- entry point


def build_report(
    history_path: Path,
    out_dir: Path,
    sweep: str | None = None,
    trend_metrics: Sequence[str] | None = None,
) -> Path:
    """Write out_dir/index.html (atomically) and its thumbnails in out_dir/img/ for sweep
    `sweep` (default: the last one); returns the index path.

    `trend_metrics` defaults to the catalogue's trend metrics; an alias is plotted under its
    catalogue name, an unknown name raises bench.catalogue.UnknownMetric. ReportError for a
    missing history file or an unknown sweep; HistoryError (from bench.history) for a file
    that is not a results database.
    """
    history_path, out_dir = Path(history_path), Path(out_dir)
    if trend_metrics is None:
        trend_metrics = catalogue.trends()
    names = list(dict.fromkeys(catalogue.canonical(name) for name in trend_metrics))
    # History() would create an empty database where none exists: refuse first.
    if not history_path.is_file():
        raise ReportError(f"{history_path}: no such results history")
    with History(history_path, create=False) as hist:
        sweep_id = _sweep_id(hist, history_path, sweep)
        info = _sweep_info(hist, sweep_id)
        jobs = sorted(hist.jobs(sweep_id), key=_job_order)
        metrics = hist.metrics(sweep_id)
        trend_rows = {name: _trend_rows(hist, name) for name in names}
        matrix = hist.sweep_matrix(sweep_id)
    img_dir = out_dir / "img"
    img_dir.mkdir(parents=True, exist_ok=True)
    figures = _figures(jobs, history_path, out_dir, img_dir)
    trends = [trend(name, rows) for name, rows in trend_rows.items()]
    page = render_page(
        info, history_path, jobs, metrics, trends, figures, difficulties(matrix, jobs, metrics)
    )
    index = out_dir / "index.html"
    write_text(index, page)
    log.info("report of sweep %r (%d jobs) written to %s", info.name, len(jobs), index)
    return index


def _sweep_id(hist: History, history_path: Path, name: str | None) -> int:
    found = hist.find_sweep(name) if name is not None else hist.last_sweep()
    if found is None:
        what = f"no sweep {name!r}" if name is not None else "no sweep recorded"
        raise ReportError(f"{history_path}: {what}")
    return found


def _sweep_info(hist: History, sweep_id: int) -> SweepInfo:
    row = hist.sweep_header(sweep_id)
    return SweepInfo(row["name"], row["started"], row["git_commit"], row["host"])


def _job_order(job: Mapping[str, Any]) -> tuple:
    seed = job.get("seed")
    return (job["scene"], job["method"], seed is None, seed if seed is not None else 0)


def _trend_rows(hist: History, name: str) -> list[dict]:
    """One metric over the whole history, rows recorded under its aliases included (an older
    history wrote geometry.completeness for geometry.recall). A job that has both keeps
    the row of the catalogue name."""
    rows = hist.metric_over_time(name)
    aliases = catalogue.info(name).aliases
    if not aliases:
        return rows

    def job(row: Mapping) -> tuple:
        return row["sweep"], row["scene"], row["method"], row["seed"]

    seen = {job(row) for row in rows}
    for alias in aliases:
        rows += [row for row in hist.metric_over_time(alias) if job(row) not in seen]
    # Stable: within a sweep the catalogue name's rows stay first.
    return sorted(rows, key=lambda row: row["started"])


# --------------------------------------------------------------------------- tables


def _unit_text(unit: str) -> str:
    return "" if unit == "1" else unit  # a plain number (a fraction) has no unit worth showing


def metric_values(metrics: Iterable[Mapping]) -> dict[str, dict[str, float | None]]:
    """{job key: {catalogue name: value}} of a sweep's metric rows. Aliases count as their
    catalogue name; unknown names are left out with one log line each."""
    by_job: dict[str, dict[str, float | None]] = {}
    unknown: dict[str, int] = {}
    for m in metrics:
        try:
            name = catalogue.canonical(m["name"])
        except catalogue.UnknownMetric:
            unknown[m["name"]] = unknown.get(m["name"], 0) + 1
            continue
        # A metric recorded twice for one job (params variants, or a name and its alias):
        # the first one counts.
        by_job.setdefault(m["key"], {}).setdefault(name, m["value"])
    for name, count in unknown.items():
        log.warning(
            "metric %r (%d rows) is not in the catalogue; left out of the report", name, count
        )
    return by_job


def table_rows(jobs: Sequence[Mapping], metrics: Iterable[Mapping]) -> list[dict[str, Any]]:
    """The per-job table: for each job, one cell per catalogue column (text and tooltip)."""
    values = metric_values(metrics)
    rows = []
    for job in jobs:
        mine = values.get(job["key"], {})
        cells = []
        for column in catalogue.columns():
            value = mine.get(column.name)
            text, _ = catalogue.display(value, column.unit)
            tip = column.name
            if value is not None:  # the value as recorded (SI), for whoever needs every digit
                tip = f"{column.name} = {value!r} {_unit_text(column.unit)}".rstrip()
            cells.append({"text": text, "tip": tip})
        rows.append({"job": job, "cells": cells})
    return rows


# --------------------------------------------------------------------------- trends


def trend_series(rows: Iterable[Mapping], unit: str) -> tuple[list[str], dict[str, list[Point]]]:
    """(sweep names in time order, {"scene / method": [Point]}) with seeds folded by median;
    `unit` is the metric's SI unit, the points are in its display unit."""
    sweeps: list[str] = []
    values: dict[str, dict[int, list[float]]] = {}
    commits: dict[int, str] = {}
    for row in rows:  # ordered by sweep start time (History.metric_over_time)
        if row["sweep"] not in sweeps:
            sweeps.append(row["sweep"])
        x = sweeps.index(row["sweep"])
        if row.get("git_commit"):  # a sweep's first known commit names it in the tooltips
            commits.setdefault(x, row["git_commit"])
        # NULL (NaN) and infinite values have no place on an axis; the table shows them.
        if row["value"] is not None and np.isfinite(row["value"]):
            label = f"{row['scene']} / {row['method']}"
            values.setdefault(label, {}).setdefault(x, []).append(row["value"])
    series = {}
    for label in sorted(values):
        points = []
        for x, vs in sorted(values[label].items()):
            text, shown = catalogue.display(statistics.median(vs), unit)
            seeds = f", median of {len(vs)} seeds" if len(vs) > 1 else ""
            commit = f" @ {commits[x][:10]}" if x in commits else ""
            tip = f"{sweeps[x]}{commit}: {label} = {text} {shown}".rstrip() + seeds
            # The plotted number is the shown one (4 significant digits): plenty for a plot,
            # and the tooltip says exactly the value under the pointer.
            points.append(Point(x, float(text), " ".join(tip.split())))
        series[label] = points
    return sweeps, series


def _short(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def _svg_id(name: str) -> str:
    return "trend-" + re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-")


def trend_figure(
    name: str,
    unit: str,
    sweeps: Sequence[str],
    series: Mapping[str, Sequence[Point]],
    marks: Mapping[str, float] | None = None,
) -> Figure:
    """The matplotlib figure of one trend: a line with a marker per point for each series,
    sweeps (or a factor's levels) along x, the display unit up y, the legend right of the
    axes. Series k has the gid `<id>-s<k>`, its legend text `<id>-l<k>`, where <id> is the
    plot's id. `marks`: series label → x of a dashed vertical line in its colour (where it
    breaks)."""
    prefix = _svg_id(name)
    fig = Figure(figsize=(5.2, max(2.8, 0.9 + 0.19 * len(series))))
    ax = fig.add_subplot()
    if not any(series.values()):
        ax.set_axis_off()
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        return fig
    lines = []
    for k, (label, points) in enumerate(series.items()):
        (line,) = ax.plot(
            [p.x for p in points],
            [p.y for p in points],
            marker="o",
            markersize=5,
            linewidth=1.5,
            color=f"C{k % 10}",
            linestyle=LINE_STYLES[k // 10 % len(LINE_STYLES)],
            label=label,
            gid=f"{prefix}-s{k}",
        )
        lines.append(line)
        if marks and label in marks:
            ax.axvline(marks[label], color=f"C{k % 10}", linestyle="--", linewidth=1)
    step = -(-len(sweeps) // MAX_SWEEP_TICKS)
    ticks = list(range(0, len(sweeps), step))
    ax.set_xticks(ticks, [_short(sweeps[x], SWEEP_CHARS) for x in ticks], rotation=30, ha="right")
    ax.set_xlim(-0.5, len(sweeps) - 0.5)
    ax.set_ylabel(_unit_text(unit))
    # Handles and labels given: matplotlib would leave out a label starting with "_" (a
    # scene may be called that) and the legend's entries would no longer be the series'.
    labels = [_short(label, LEGEND_CHARS) for label in series]
    legend = ax.legend(lines, labels, loc="upper left", bbox_to_anchor=(1.02, 1), frameon=False)
    for k, text in enumerate(legend.get_texts()):
        text.set_gid(f"{prefix}-l{k}")
    return fig


def trend_svg(
    name: str,
    unit: str,
    sweeps: Sequence[str],
    series: Mapping[str, Sequence[Point]],
    marks: Mapping[str, float] | None = None,
) -> str:
    """One trend as an inline SVG element: matplotlib's drawing with a <title> per point
    (its tooltip), per shortened legend entry and for the plot."""
    with matplotlib.rc_context({**PLOT_RC, "svg.hashsalt": name}):
        fig = trend_figure(name, unit, sweeps, series, marks)
        buffer = io.StringIO()
        fig.savefig(buffer, format="svg", bbox_inches="tight", metadata={"Date": None})
    root = ET.fromstring(buffer.getvalue())
    for metadata in root.findall(f"{{{SVG_NS}}}metadata"):  # RDF about matplotlib: not needed
        root.remove(metadata)
    root.set("class", "trend")
    root.set("data-metric", name)
    root.set("role", "img")
    root.set("aria-label", name)
    _add_title(root, name, first=True)
    prefix = _svg_id(name)
    groups = {}
    for group in root.iter(f"{{{SVG_NS}}}g"):
        gid = group.attrib.pop("id", None)
        # matplotlib names every group (figure_1, axes_1, …) alike in every plot, and
        # nothing refers to them: ids must be unique in the page, so only ours stay.
        if gid is not None and gid.startswith(f"{prefix}-"):
            group.set("id", gid)
            groups[gid] = group
    if not any(series.values()):  # the "no data" plot
        return ET.tostring(root, encoding="unicode")
    for k, (label, points) in enumerate(series.items()):
        line = groups[f"{prefix}-s{k}"]
        # matplotlib draws a line's markers as one <use> each, in the order of the points.
        markers = list(line.iter(f"{{{SVG_NS}}}use"))
        if len(markers) == len(points):
            for marker, point in zip(markers, points, strict=True):
                _add_title(marker, point.tip)
        else:  # a point not drawn (not finite): keep every tooltip, on the whole line
            log.warning(
                "%s: %d markers for %d points of %r", name, len(markers), len(points), label
            )
            _add_title(line, "\n".join(p.tip for p in points), first=True)
        if _short(label, LEGEND_CHARS) != label:
            _add_title(groups[f"{prefix}-l{k}"], label, first=True)
    return ET.tostring(root, encoding="unicode")


def _add_title(element: ET.Element, text: str, first: bool = False) -> None:
    title = ET.Element(f"{{{SVG_NS}}}title")
    title.text = text
    if first:
        element.insert(0, title)
    else:
        element.append(title)


def trend(name: str, rows: Iterable[Mapping]) -> Trend:
    """The trend plot of catalogue metric `name` from its rows over the history."""
    info = catalogue.info(name)
    sweeps, series = trend_series(rows, info.unit)
    unit = _unit_text(info.display_unit)
    caption = (
        f"{info.label or name}{f' ({unit})' if unit else ''}: median over seeds per scene / "
        f"method, {len(series)} series over {len(sweeps)} sweeps"
    )
    # Markup: the SVG's text was escaped where it was written (matplotlib, ElementTree).
    return Trend(name, info.meaning, caption, Markup(trend_svg(name, unit, sweeps, series)))


# --------------------------------------------------------------------------- difficulty

# A difficulty sweep (a matrix with `factors`, bench/robustness.toml): what is drawn against
# each factor's levels, and where a method is said to break.
DIFFICULTY_METRICS = (
    "trajectory.registered_fraction",
    "trajectory.ate_rmse_sim3",
    "surface.panorama_coverage",
    "surface.panorama_coverage_seen",
)
BREAKING_REGISTERED = 0.9  # registered fraction (median over seeds) below this: broken


class Difficulty(NamedTuple):
    """One factor of a difficulty sweep as the page shows it."""

    field: str
    caption: str
    plots: list[Trend]


def factor_level(scene: str) -> tuple[str, str, str] | None:
    """(base scene, field, level) of a difficulty job's scene label (`tiny@wall.richness=0.6`,
    bench.sweep.Job.label), or None for a plain scene."""
    base, at, change = scene.rpartition("@")
    field, eq, level = change.partition("=")
    return (base, field, level) if at and eq and base and field else None


def difficulty_series(
    jobs: Sequence[Mapping],
    values: Mapping[str, Mapping[str, float | None]],
    field: str,
    levels: Sequence[str],
    name: str,
) -> dict[str, list[Point]]:
    """{"scene / method": [Point at each level's index]}: metric `name` (display unit) at
    each level of `field`, the median over seeds. A failed job's missing registered
    fraction counts as 0: a run that registered nothing broke."""
    unit = catalogue.info(name).unit
    found: dict[str, dict[int, list[float]]] = {}
    for job in jobs:
        parsed = factor_level(job["scene"])
        if parsed is None or parsed[1] != field or parsed[2] not in levels:
            continue
        value = values.get(job["key"], {}).get(name)
        if value is None and name == "trajectory.registered_fraction":
            value = 0.0
        if value is None or not np.isfinite(value):
            continue
        label = f"{parsed[0]} / {job['method']}"
        found.setdefault(label, {}).setdefault(levels.index(parsed[2]), []).append(value)
    series = {}
    for label in sorted(found):
        points = []
        for x, vs in sorted(found[label].items()):
            text, shown = catalogue.display(statistics.median(vs), unit)
            tip = f"{field} = {levels[x]}: {label} = {text} {shown}".rstrip()
            points.append(Point(x, float(text), f"{tip}, median of {len(vs)} seed(s)"))
        series[label] = points
    return series


def breaking_points(registered: Mapping[str, Sequence[Point]]) -> dict[str, float]:
    """Series label → the first level index where registration falls below
    BREAKING_REGISTERED (display unit: a fraction), for the series that break."""
    out = {}
    for label, points in registered.items():
        broken = [p.x for p in points if p.y < BREAKING_REGISTERED]
        if broken:
            out[label] = float(min(broken))
    return out


def difficulties(
    matrix: Mapping[str, Any], jobs: Sequence[Mapping], metrics: Iterable[Mapping]
) -> list[Difficulty]:
    """The difficulty plots of a sweep whose matrix has factors (none otherwise)."""
    values = metric_values(metrics)
    out = []
    for factor in matrix.get("factors") or []:
        field, levels = factor["field"], [str(level) for level in factor["levels"]]
        series = {n: difficulty_series(jobs, values, field, levels, n) for n in DIFFICULTY_METRICS}
        marks = breaking_points(series["trajectory.registered_fraction"])
        plots = []
        for name, lines in series.items():
            info = catalogue.info(name)
            unit = _unit_text(info.display_unit)
            svg = trend_svg(f"{name} vs {field}", unit, levels, lines, marks)
            plots.append(Trend(name, info.meaning, info.label or name, Markup(svg)))
        broken = ", ".join(f"{label} at {levels[int(x)]}" for label, x in marks.items())
        caption = f"{field}: levels {', '.join(levels)}; " + (
            f"breaks (registered < {BREAKING_REGISTERED:.0%}): {broken}"
            if marks
            else f"no method falls below {BREAKING_REGISTERED:.0%} registered"
        )
        out.append(Difficulty(field, caption, plots))
    return out


# --------------------------------------------------------------------------- thumbnails


def _resolve(folder: str | None, history_path: Path) -> Path | None:
    """A job's recorded folder; a relative one was relative to the sweep's working folder,
    which is usually the history's folder or its parent."""
    if not folder:
        return None
    path = Path(folder)
    if path.is_absolute():
        return path
    for base in (Path.cwd(), history_path.parent, history_path.parent.parent):
        if (base / path).is_dir():
            return base / path
    return path


def _read(path: Path | None) -> np.ndarray | None:
    """An image as OpenCV holds it (BGR/BGRA, 8-bit), or None when missing or unreadable."""
    import cv2

    if path is None or not path.is_file():
        return None
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        log.warning("%s: not a readable image; left out of the report", path)
        return None
    if image.dtype == np.uint16:  # 16-bit PNGs: a thumbnail needs 8 bits
        image = (image >> 8).astype(np.uint8)
    return image


def thumbnail(image: np.ndarray, max_s: int = THUMB_S_PX) -> np.ndarray:
    """Downscaled to at most max_s rows (s), then rotated so s runs left to right (θ upwards)."""
    import cv2

    scale = min(1.0, max_s / image.shape[0])
    if scale < 1.0:
        size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)  # area: no aliasing
    return cv2.rotate(image, cv2.ROTATE_90_COUNTERCLOCKWISE)


def heatmap_thumbnail(heat: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    """The displacement heatmap rotated like the thumbnails and blown up with nearest
    neighbour (one cell per patch stays a visible block) to `size` (height, width)."""
    import cv2

    rotated = cv2.rotate(heat, cv2.ROTATE_90_COUNTERCLOCKWISE)
    if size is None:  # no panorama thumbnail to match: 32 px per cell, at most THUMB_S_PX wide
        scale = min(32.0, THUMB_S_PX / rotated.shape[1])
        size = (max(1, round(rotated.shape[0] * scale)), max(1, round(rotated.shape[1] * scale)))
    return cv2.resize(rotated, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)


def _write_image(path: Path, image: np.ndarray) -> Thumb:
    """Encode by the file's suffix and write atomically, like every file BoreBench writes."""
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if path.suffix == ".jpg" else []
    ok, data = cv2.imencode(path.suffix, image, params)
    if not ok:
        raise OSError(f"{path}: could not encode image")
    write_bytes(path, data.tobytes())
    return Thumb(path.name, image.shape[1], image.shape[0])


@dataclass
class JobImages:
    """A complete job's thumbnails (None when missing) and relative links to its folders."""

    job: Mapping[str, Any]
    panorama: Thumb | None = None
    atlas: Thumb | None = None
    heatmap: Thumb | None = None
    geometry: Thumb | None = None  # the wall heatmap of geometry errors
    dataset_href: str | None = None
    run_href: str | None = None

    @property
    def caption(self) -> str:
        seed = self.job.get("seed")
        return f"{self.job['scene']} / {self.job['method']}" + (
            f" / seed {seed}" if seed is not None else ""
        )

    @property
    def links(self) -> list[tuple[str, str | None]]:
        return [("dataset", self.dataset_href), ("run", self.run_href)]

    @property
    def cells(self) -> list[Cell]:
        """The image slots: panorama, atlas and displacement for a method that unwraps the
        wall (or one that made nothing), the atlas beside the geometry heatmap for one that
        only reconstructs geometry."""
        atlas = Cell("truth atlas", "truth/atlas.png", self.atlas)
        cells = [atlas]
        if self.panorama or self.heatmap or not self.geometry:
            cells = [
                Cell("panorama", "panorama.png", self.panorama),
                atlas,
                Cell("displacement error", "panorama_displacement.png", self.heatmap),
            ]
        if self.geometry:
            label = "geometry error: accuracy (top), completeness (bottom), 0 to 2τ"
            cells.append(Cell(label, "geometry_heatmap.png", self.geometry))
        return cells


def _figures(
    jobs: Sequence[Mapping], history_path: Path, out_dir: Path, img_dir: Path
) -> list[JobImages]:
    atlases: dict[Path, Thumb | None] = {}  # jobs of one scene share an atlas
    return [
        _job_images(index, job, history_path, out_dir, img_dir, atlases)
        for index, job in enumerate(jobs)
        if job["status"] == "complete"
    ]


def _job_images(
    index: int,
    job: Mapping[str, Any],
    history_path: Path,
    out_dir: Path,
    img_dir: Path,
    atlases: dict[Path, Thumb | None],
) -> JobImages:
    """Thumbnails of one complete job, written to img_dir; the atlas once per dataset."""
    stem = f"{index:03d}-{re.sub(r'[^A-Za-z0-9_.-]+', '-', job['key'])[:80]}"
    dataset = _resolve(job.get("dataset_dir"), history_path)
    run = _resolve(job.get("run_dir"), history_path)
    fig = JobImages(job, dataset_href=_href(dataset, out_dir), run_href=_href(run, out_dir))
    fig.panorama = _save_thumb(run and run / "panorama.png", img_dir / f"{stem}-panorama.png")
    if dataset is not None:
        key = dataset.resolve()
        if key not in atlases:
            atlases[key] = _save_thumb(
                dataset / "truth" / "atlas.png", img_dir / f"{stem}-atlas.jpg"
            )
        fig.atlas = atlases[key]
    heat = _read(run and run / "panorama_displacement.png")
    if heat is not None:
        size = (fig.panorama.height, fig.panorama.width) if fig.panorama else None
        fig.heatmap = _write_image(
            img_dir / f"{stem}-displacement.png", heatmap_thumbnail(heat, size)
        )
    geometry = run and run / "geometry_heatmap.png"
    if geometry is not None and geometry.is_file():
        fig.geometry = _save_thumb(geometry, img_dir / f"{stem}-geometry.png")
    return fig


def _save_thumb(source: Path | None, target: Path) -> Thumb | None:
    image = _read(source)
    if image is None:
        if source is not None:
            log.info("%s: missing; the report shows a placeholder", source)
        return None
    if target.suffix == ".jpg" and image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]  # JPEG has no alpha
    return _write_image(target, thumbnail(image))


def _href(folder: Path | None, out_dir: Path) -> str | None:
    """A relative href from the report to `folder`, or None when there is no such folder."""
    if folder is None or not folder.is_dir():
        return None
    rel = os.path.relpath(folder.resolve(), out_dir.resolve())
    return urllib.parse.quote(Path(rel).as_posix()) + "/"


# --------------------------------------------------------------------------- page


@cache
def _templates() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("bench", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,  # a misspelt field fails the build, not the reader
        trim_blocks=True,
        lstrip_blocks=True,
    )


def render_page(
    info: SweepInfo,
    history_path: Path,
    jobs: Sequence[Mapping],
    metrics: Sequence[Mapping],
    trends: Sequence[Trend],
    figures: Sequence[JobImages],
    difficulty: Sequence[Difficulty] = (),
) -> str:
    """The whole page as one string."""
    failed = [job for job in jobs if job["status"] == "failed"]
    return (
        _templates()
        .get_template("report.html.j2")
        .render(
            title=f"BoreBench sweep {info.name}",
            info=info,
            history_path=str(history_path),
            complete=len(jobs) - len(failed),
            failed=failed,
            columns=catalogue.columns(),
            rows=table_rows(jobs, metrics),
            trends=trends,
            figures=figures,
            difficulty=difficulty,
        )
    )
