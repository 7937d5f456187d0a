"""A static HTML report of one benchmark sweep, built from the results history.

The page is self-contained (inline CSS, hand-written inline SVG, a few lines of inline script,
no external resources) and sits next to an img/ folder of thumbnails, so it opens from a file
system or any static file server. Jobs' folders are linked by relative hrefs: the report keeps
working when the sweep folder and the report move together.
"""

from __future__ import annotations

import html
import logging
import math
import os
import re
import statistics
import urllib.parse
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .history import History, write_text_atomically

log = logging.getLogger(__name__)

DEFAULT_TRENDS: tuple[str, ...] = (
    "trajectory.ate_rmse_sim3",
    "surface.panorama_coverage",
    "panorama.displacement_median",
    "cost.total_s",
)

# Metric name -> column header of the per-job table, in column order.
KEY_METRICS: tuple[tuple[str, str], ...] = (
    ("trajectory.registered_fraction", "registered fraction"),
    ("trajectory.ate_rmse_sim3", "ATE sim3"),
    ("surface.panorama_coverage", "panorama coverage"),
    ("panorama.displacement_median", "displacement median"),
    ("panorama.displacement_p95", "displacement p95"),
    ("surface.mesh_coverage", "mesh coverage"),
    ("surface.panorama_area", "panorama area"),
    ("fit.diameter_error", "fit diameter error"),
    ("cost.total_s", "total time"),
)

THUMB_S_PX = 800  # the longest a thumbnail may be along s (its width once rotated)
JPEG_QUALITY = 85
MISSING = "—"
PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)

# SVG plot geometry (px): the plot area's edges, then where the legend starts.
SVG_W, SVG_H = 560, 280
PLOT_L, PLOT_R, PLOT_T, PLOT_B = 70, 370, 20, 210
LEGEND_X = 384


class ReportError(Exception):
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


# --------------------------------------------------------------------------- entry point


def build_report(
    history_path: Path,
    out_dir: Path,
    sweep: str | None = None,
    trend_metrics: Sequence[str] = DEFAULT_TRENDS,
) -> Path:
    """Write out_dir/index.html (atomically) and its thumbnails in out_dir/img/ for sweep
    `sweep` (default: the last one); returns the index path.

    ReportError for a missing history file or an unknown sweep; HistoryError (from
    bench.history) for a file that is not a results database.
    """
    history_path, out_dir = Path(history_path), Path(out_dir)
    # History() would create an empty database where none exists: refuse first.
    if not history_path.is_file():
        raise ReportError(f"{history_path}: no such results history")
    with History(history_path) as hist:
        sweep_id = _sweep_id(hist, history_path, sweep)
        info = _sweep_info(hist, sweep_id)
        jobs = sorted(hist.jobs(sweep_id), key=_job_order)
        metrics = hist.metrics(sweep_id)
        trends = {name: _trend(hist, name) for name in trend_metrics}
    img_dir = out_dir / "img"
    img_dir.mkdir(parents=True, exist_ok=True)
    figures = _figures(jobs, history_path, out_dir, img_dir)
    page = render_page(info, history_path, jobs, metrics, trends, figures)
    index = out_dir / "index.html"
    write_text_atomically(index, page)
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


def _trend(hist: History, name: str) -> tuple[str | None, list[dict]]:
    """(unit, rows) of one metric over the whole history."""
    return hist.metric_unit(name), hist.metric_over_time(name)


# --------------------------------------------------------------------------- values


def shown(value: float | None, unit: str | None) -> tuple[str, str]:
    """(value, unit) as people read them (bench.cli.display); a dash for no value."""
    # Imported here: bench.cli is the command line and may import this module itself.
    from .cli import display

    unit = unit or "1"
    if value is None:
        return MISSING, display(0.0, unit)[1]
    return display(value, unit)


def _esc(value: Any) -> str:
    return html.escape("" if value is None else str(value), quote=True)


def _unit_suffix(unit: str) -> str:
    # "1" is a plain number (a fraction): no unit worth showing.
    return "" if unit in ("", "1") else unit


# --------------------------------------------------------------------------- tables


def metrics_table(jobs: Sequence[Mapping], metrics: Iterable[Mapping]) -> str:
    """The per-job table of KEY_METRICS: one row per job, sorted as given."""
    by_job: dict[str, dict[str, tuple[float | None, str | None]]] = {}
    units: dict[str, str | None] = {}
    for m in metrics:
        # A metric recorded twice for one job (params variants): the first one counts.
        by_job.setdefault(m["key"], {}).setdefault(m["name"], (m["value"], m["unit"]))
        if m["unit"] is not None:
            units.setdefault(m["name"], m["unit"])
    head = "".join(
        f'<th title="{_esc(name)}">{_esc(label)}'
        f'<br><span class="unit">{_esc(_unit_suffix(shown(None, units.get(name))[1]))}</span></th>'
        for name, label in KEY_METRICS
    )
    body = "\n".join(_metrics_row(job, by_job.get(job["key"], {})) for job in jobs)
    return (
        '<table id="metrics">\n<thead><tr><th>scene</th><th>method</th><th>seed</th>'
        f"<th>status</th>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"
    )


def _metrics_row(job: Mapping, values: Mapping[str, tuple[float | None, str | None]]) -> str:
    cells = []
    for name, _label in KEY_METRICS:
        value, unit = values.get(name, (None, None))
        text, _ = shown(value, unit)
        tip = f"{name} = {value!r} {unit or ''}".rstrip() if value is not None else name
        cells.append(f'<td class="num" title="{_esc(tip)}">{_esc(text)}</td>')
    status = job["status"]
    return (
        f'<tr class="{_esc(status)}"><td>{_esc(job["scene"])}</td><td>{_esc(job["method"])}</td>'
        f'<td class="num">{_esc(job.get("seed"))}</td><td>{_esc(status)}</td>'
        f"{''.join(cells)}</tr>"
    )


def failed_table(jobs: Sequence[Mapping]) -> str:
    """The table of failed jobs and their reasons; a sentence when none failed."""
    failed = [job for job in jobs if job["status"] == "failed"]
    if not failed:
        return '<p id="no-failures">No job failed.</p>'
    rows = "\n".join(
        f"<tr><td>{_esc(j['scene'])}</td><td>{_esc(j['method'])}</td>"
        f'<td class="num">{_esc(j.get("seed"))}</td><td><code>{_esc(j["key"])}</code></td>'
        f'<td><pre class="reason">{_esc(j.get("reason") or "(no reason recorded)")}</pre></td></tr>'
        for j in failed
    )
    return (
        '<table id="failed">\n<thead><tr><th>scene</th><th>method</th><th>seed</th>'
        f"<th>key</th><th>reason</th></tr></thead>\n<tbody>\n{rows}\n</tbody>\n</table>"
    )


# --------------------------------------------------------------------------- trends


def trend_series(rows: Iterable[Mapping], unit: str | None) -> tuple[list[str], dict]:
    """(sweep names in time order, {"scene / method": [Point]}) with seeds folded by median."""
    sweeps: list[str] = []
    values: dict[str, dict[int, list[float]]] = {}
    commits: dict[int, str | None] = {}
    for row in rows:  # ordered by sweep start time (History.metric_over_time)
        if row["sweep"] not in sweeps:
            sweeps.append(row["sweep"])
        x = sweeps.index(row["sweep"])
        commits.setdefault(x, row.get("git_commit"))
        # NULL (NaN) and infinite values have no place on an axis; the table shows them.
        if row["value"] is not None and math.isfinite(row["value"]):
            label = f"{row['scene']} / {row['method']}"
            values.setdefault(label, {}).setdefault(x, []).append(row["value"])
    series = {}
    for label in sorted(values):
        points = []
        for x, vs in sorted(values[label].items()):
            text, u = shown(statistics.median(vs), unit)
            seeds = f", median of {len(vs)} seeds" if len(vs) > 1 else ""
            commit = f" @ {commits[x][:10]}" if commits.get(x) else ""
            tip = f"{sweeps[x]}{commit}: {label} = {text} {_unit_suffix(u)}{seeds}"
            # The plotted number is the shown one (4 significant digits): plenty for a plot.
            points.append(Point(x, float(text), " ".join(tip.split())))
        series[label] = points
    return sweeps, series


def _y_range(series: Mapping[str, Sequence[Point]]) -> tuple[float, float]:
    ys = [p.y for points in series.values() for p in points]
    lo, hi = min(ys), max(ys)
    if hi == lo:  # one value: open a band around it so the line sits mid-plot
        pad = abs(lo) * 0.1 or 1.0
        lo, hi = lo - pad, hi + pad
    return lo, hi


def svg_line_plot(
    title: str, unit: str, sweeps: Sequence[str], series: Mapping[str, Sequence[Point]]
) -> str:
    """An inline SVG line plot: axes, one polyline and its points (with tooltips) per series."""
    # Taller than usual when the legend needs it: one 14 px line per series.
    height = max(SVG_H, PLOT_T + 14 * len(series) + 10)
    head = (
        f'<svg class="trend" data-metric="{_esc(title)}" '
        f'width="{SVG_W}" height="{height}" viewBox="0 0 {SVG_W} {height}" role="img" '
        f'aria-label="{_esc(title)}"><title>{_esc(title)}</title>'
    )
    if not any(series.values()):
        middle = f'x="{SVG_W // 2}" y="{SVG_H // 2}" text-anchor="middle"'
        return f"{head}<text {middle}>no data</text></svg>"
    lo, hi = _y_range(series)

    def sx(x: int) -> float:
        return (
            (PLOT_L + PLOT_R) / 2
            if len(sweeps) < 2
            else PLOT_L + x * (PLOT_R - PLOT_L) / (len(sweeps) - 1)
        )

    def sy(y: float) -> float:
        return PLOT_B - (y - lo) * (PLOT_B - PLOT_T) / (hi - lo)

    parts = [head, _svg_axes(lo, hi, sweeps, sx, sy, unit)]
    for i, (label, points) in enumerate(series.items()):
        parts.append(_svg_series(i, label, points, sx, sy))
    parts.append("</svg>")
    return "".join(parts)


def _svg_series(i: int, label: str, points: Sequence[Point], sx, sy) -> str:
    """One series: its polyline, its points with tooltips, and its legend entry."""
    colour = PALETTE[i % len(PALETTE)]
    coords = " ".join(f"{sx(p.x):.1f},{sy(p.y):.1f}" for p in points)
    parts = [
        f'<polyline class="series" fill="none" stroke="{colour}" stroke-width="2" '
        f'points="{coords}"/>'
    ]
    parts += [
        f'<circle cx="{sx(p.x):.1f}" cy="{sy(p.y):.1f}" r="4" fill="{colour}">'
        f"<title>{_esc(p.tip)}</title></circle>"
        for p in points
    ]
    y = PLOT_T + 14 * i + 6
    parts.append(
        f'<rect x="{LEGEND_X}" y="{y - 8}" width="10" height="10" fill="{colour}"/>'
        f'<text x="{LEGEND_X + 16}" y="{y + 1}" class="legend">{_esc(_short(label, 28))}'
        f"<title>{_esc(label)}</title></text>"
    )
    return "".join(parts)


def _svg_axes(lo: float, hi: float, sweeps: Sequence[str], sx, sy, unit: str) -> str:
    parts = [
        f'<line class="axis" x1="{PLOT_L}" y1="{PLOT_B}" x2="{PLOT_R}" y2="{PLOT_B}"/>',
        f'<line class="axis" x1="{PLOT_L}" y1="{PLOT_T}" x2="{PLOT_L}" y2="{PLOT_B}"/>',
        f'<text class="tick" x="14" y="{(PLOT_T + PLOT_B) / 2:.0f}" text-anchor="middle" '
        f'transform="rotate(-90 14 {(PLOT_T + PLOT_B) / 2:.0f})">{_esc(_unit_suffix(unit))}</text>',
    ]
    for k in range(5):
        v = lo + (hi - lo) * k / 4
        y = sy(v)
        parts.append(
            f'<line class="grid" x1="{PLOT_L}" y1="{y:.1f}" x2="{PLOT_R}" y2="{y:.1f}"/>'
            f'<text class="tick" x="{PLOT_L - 6}" y="{y + 4:.1f}" text-anchor="end">{v:.4g}</text>'
        )
    step = max(1, -(-len(sweeps) // 10))  # at most about ten sweep labels
    for x in range(0, len(sweeps), step):
        px = sx(x)
        parts.append(
            f'<text class="tick" x="{px:.1f}" y="{PLOT_B + 16}" text-anchor="end" '
            f'transform="rotate(-30 {px:.1f} {PLOT_B + 16})">{_esc(_short(sweeps[x], 18))}'
            f"<title>{_esc(sweeps[x])}</title></text>"
        )
    return "".join(parts)


def _short(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def trends_section(trends: Mapping[str, tuple[str | None, list[dict]]]) -> str:
    """One titled SVG plot per trend metric."""
    blocks = []
    for name, (unit, rows) in trends.items():
        sweeps, series = trend_series(rows, unit)
        shown_unit = shown(None, unit)[1]
        blocks.append(
            f'<div class="plot"><h3>{_esc(name)}</h3>'
            f"{svg_line_plot(name, shown_unit, sweeps, series)}</div>"
        )
    return "\n".join(blocks)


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


def _write_image(path: Path, image: np.ndarray) -> None:
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if path.suffix == ".jpg" else []
    if not cv2.imwrite(str(path), image, params):
        raise OSError(f"{path}: could not write image")


@dataclass
class Figure:
    """A complete job's thumbnails (file names under img/, None when missing) and folders."""

    job: Mapping[str, Any]
    panorama: tuple[str, int, int] | None = None  # (file name, width, height)
    atlas: tuple[str, int, int] | None = None
    heatmap: tuple[str, int, int] | None = None
    geometry: tuple[str, int, int] | None = None  # the wall heatmap of geometry errors
    dataset_href: str | None = None
    run_href: str | None = None


def _figures(
    jobs: Sequence[Mapping], history_path: Path, out_dir: Path, img_dir: Path
) -> list[Figure]:
    atlases: dict[Path, tuple[str, int, int] | None] = {}  # jobs of one scene share an atlas
    figures = []
    for index, job in enumerate(jobs):
        if job["status"] == "complete":
            figures.append(_figure(index, job, history_path, out_dir, img_dir, atlases))
    return figures


def _figure(
    index: int,
    job: Mapping[str, Any],
    history_path: Path,
    out_dir: Path,
    img_dir: Path,
    atlases: dict[Path, tuple[str, int, int] | None],
) -> Figure:
    """Thumbnails of one complete job, written to img_dir; the atlas once per dataset."""
    stem = f"{index:03d}-{re.sub(r'[^A-Za-z0-9_.-]+', '-', job['key'])[:80]}"
    dataset = _resolve(job.get("dataset_dir"), history_path)
    run = _resolve(job.get("run_dir"), history_path)
    fig = Figure(job, dataset_href=_href(dataset, out_dir), run_href=_href(run, out_dir))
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
        size = (fig.panorama[2], fig.panorama[1]) if fig.panorama else None
        thumb = heatmap_thumbnail(heat, size)
        _write_image(img_dir / f"{stem}-displacement.png", thumb)
        fig.heatmap = (f"{stem}-displacement.png", thumb.shape[1], thumb.shape[0])
    geometry = run and run / "geometry_heatmap.png"
    if geometry is not None and geometry.is_file():
        fig.geometry = _save_thumb(geometry, img_dir / f"{stem}-geometry.png")
    return fig


def _save_thumb(source: Path | None, target: Path) -> tuple[str, int, int] | None:
    image = _read(source)
    if image is None:
        if source is not None:
            log.info("%s: missing; the report shows a placeholder", source)
        return None
    if target.suffix == ".jpg" and image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]  # JPEG has no alpha
    thumb = thumbnail(image)
    _write_image(target, thumb)
    return target.name, thumb.shape[1], thumb.shape[0]


def _href(folder: Path | None, out_dir: Path) -> str | None:
    """A relative href from the report to `folder`, or None when there is no such folder."""
    if folder is None or not folder.is_dir():
        return None
    rel = os.path.relpath(folder.resolve(), out_dir.resolve())
    return urllib.parse.quote(Path(rel).as_posix()) + "/"


# --------------------------------------------------------------------------- page


def figure_html(fig: Figure) -> str:
    """One complete job's thumbnails and folder links."""
    job = fig.job
    caption = f"{job['scene']} / {job['method']} / seed {job.get('seed')}"
    links = " · ".join(
        f'<a href="{_esc(href)}">{what}</a>' if href else f"{what} folder missing"
        for what, href in (("dataset", fig.dataset_href), ("run", fig.run_href))
    )
    cells = [_img_cell("truth atlas", "truth/atlas.png", fig.atlas)]
    if fig.panorama or fig.heatmap or not fig.geometry:  # a method that unwraps the wall
        cells = [
            _img_cell("panorama", "panorama.png", fig.panorama),
            cells[0],
            _img_cell("displacement error", "panorama_displacement.png", fig.heatmap),
        ]
    if fig.geometry:
        label = "geometry error: accuracy (top), completeness (bottom), 0 to 2τ"
        cells.append(_img_cell(label, "geometry_heatmap.png", fig.geometry))
    return (
        f'<figure class="job"><figcaption>{_esc(caption)} — {links}</figcaption>'
        f'<div class="thumbs">{"".join(cells)}</div></figure>'
    )


def _img_cell(label: str, source: str, thumb: tuple[str, int, int] | None) -> str:
    if thumb is None:
        return (
            f'<div class="thumb missing"><span>{_esc(label)}</span><p>no {_esc(source)}</p></div>'
        )
    name, width, height = thumb
    return (
        f'<div class="thumb"><span>{_esc(label)} (s →)</span>'
        f'<img src="img/{_esc(urllib.parse.quote(name))}" width="{width}" height="{height}" '
        f'alt="{_esc(label)}"></div>'
    )


STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5em; color: #222; background: #fff; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; vertical-align: top; }
th { background: #eef; } .unit { font-weight: normal; color: #555; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.failed { background: #fee; }
pre.reason { white-space: pre-wrap; margin: 0; max-width: 70em; }
.plot { display: inline-block; margin: 0 1em 1em 0; } .plot h3 { margin: 0; font-size: 14px; }
svg.trend .axis { stroke: #333; } svg.trend .grid { stroke: #eee; }
svg.trend text { font-size: 11px; fill: #333; }
figure.job { margin: 0 0 1.5em; } figcaption { font-weight: bold; margin-bottom: 0.3em; }
.thumbs { display: grid; grid-template-columns: 1fr 1fr; gap: 6px; }
.thumb img { width: 100%; height: auto; image-rendering: pixelated; display: block;
  background: repeating-conic-gradient(#ddd 0 25%, #fff 0 50%) 0 0 / 16px 16px; }
.thumb span { font-size: 12px; color: #555; }
.missing p { border: 1px dashed #aaa; color: #777; padding: 1em; margin: 0; }
"""

# Counts the images that loaded, for people (the footer) and for browser tests (the DOM).
SCRIPT = """
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.dataset.imagesTotal = String(imgs.length);
  document.body.dataset.imagesLoaded = String(ok);
  var out = document.getElementById("images-loaded");
  if (out) { out.textContent = ok + " of " + imgs.length + " images loaded"; }
});
"""


def render_page(
    info: SweepInfo,
    history_path: Path,
    jobs: Sequence[Mapping],
    metrics: Sequence[Mapping],
    trends: Mapping[str, tuple[str | None, list[dict]]],
    figures: Sequence[Figure],
) -> str:
    """The whole page as one string."""
    failed = sum(job["status"] == "failed" for job in jobs)
    title = f"BoreBench sweep {info.name}"
    facts = (
        f"started {_esc(info.started)} · commit <code>{_esc(info.git_commit or 'unknown')}</code>"
        f" · host {_esc(info.host or 'unknown')} · {len(jobs) - failed} complete, {failed} failed"
        f" · history <code>{_esc(history_path)}</code>"
    )
    jobs_html = "\n".join(figure_html(fig) for fig in figures) or "<p>No complete job.</p>"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_esc(title)}</title>
<style>{STYLE}</style>
</head>
<body>
<h1>{_esc(title)}</h1>
<p class="facts">{facts}</p>
<h2>Metrics</h2>
{metrics_table(jobs, metrics)}
<h2>Failed jobs</h2>
{failed_table(jobs)}
<h2>Trends</h2>
<section id="trends">
{trends_section(trends)}
</section>
<h2>Panoramas</h2>
<section id="jobs">
{jobs_html}
</section>
<p><small id="images-loaded"></small></p>
<script>{SCRIPT}</script>
</body>
</html>
"""
