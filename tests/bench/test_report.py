"""The static HTML sweep report: content, escaping, thumbnails, the matplotlib trend plots,
metric names read through the catalogue, and rendering in real Chromium."""

from __future__ import annotations

import html
import logging
import re
import shutil
import subprocess
import urllib.parse
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
import pytest

from bench import catalogue
from bench.history import History
from bench.report import (
    Point,
    ReportError,
    build_report,
    trend_figure,
    trend_series,
    trend_svg,
)
from formats.errors import BoreBenchError

EVIL = "<script>alert(1)</script> & \"double\" 'single' quotes"
PANO_SHAPE = (1200, 120)  # (s rows, θ columns): thumbnails become 800 × 80
ATLAS_SHAPE = (2400, 240)


# --------------------------------------------------------------------------- synthetic history


def write_images(dataset: Path, run: Path) -> None:
    """A panorama (RGBA, brighter along s), its truth atlas and its displacement heatmap."""
    rows, cols = PANO_SHAPE
    ramp = np.linspace(20, 235, rows, dtype=np.float32)[:, None].repeat(cols, 1)
    stripes = 30 * np.sin(np.arange(cols) / 6.0)[None, :]
    grey = np.clip(ramp + stripes, 0, 255).astype(np.uint8)
    alpha = np.full_like(grey, 255)
    alpha[: rows // 10] = 0  # uncovered start, as a real panorama has
    pano = np.dstack([grey, np.roll(grey, 7, 1), 255 - grey, alpha])
    run.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(run / "panorama.png"), pano)
    rng = np.random.default_rng(0)
    atlas = rng.integers(0, 256, (*ATLAS_SHAPE, 3), dtype=np.uint8)
    (dataset / "truth").mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(dataset / "truth" / "atlas.png"), atlas)
    cells = rng.integers(0, 256, (-(-rows // 32), -(-cols // 32)), dtype=np.uint8)
    cv2.imwrite(str(run / "panorama_displacement.png"), cv2.applyColorMap(cells, 2))


def scores(ate_m: float, coverage: float, disp_m: float, total_s: float) -> dict:
    metrics = [
        ("trajectory.registered_fraction", 0.95, "1"),
        ("trajectory.ate_rmse_sim3", ate_m, "m"),
        ("surface.panorama_coverage", coverage, "1"),
        ("panorama.displacement_median", disp_m, "m"),
        ("panorama.displacement_p95", 3 * disp_m, "m"),
        ("surface.mesh_coverage", 0.8, "1"),
        ("surface.panorama_area", 0.25, "m^2"),
        ("fit.diameter_error", 0.01, "1"),
        ("profile.error_mean", 0.0001, "m"),
        ("cost.total_s", total_s, "s"),
    ]
    return {"metrics": [{"name": n, "value": v, "unit": u} for n, v, u in metrics]}


def add_sweep(hist: History, root: Path, name: str, commit: str, factor: float) -> None:
    sweep_id = hist.start_sweep(name, {"scenes": ["copper", "steel"]}, git_commit=commit)
    for scene, method in (("copper", "colmap"), ("copper", "unwrap"), ("steel", "colmap")):
        key = f"{scene}-{method}-1"
        dataset = root / "datasets" / scene
        run = root / "runs" / name / scene / method / "seed1"
        job = {
            "key": key,
            "scene": scene,
            "method": method,
            "seed": 1,
            "dataset_dir": str(dataset),
            "run_dir": str(run),
        }
        if scene == "steel":
            run.mkdir(parents=True, exist_ok=True)
            hist.record_job(sweep_id, {**job, "status": "failed", "reason": EVIL}, None)
            continue
        write_images(dataset, run)
        hist.record_job(
            sweep_id,
            {**job, "status": "complete"},
            scores(0.0012 * factor, 0.9 / factor, 0.0004 * factor, 60.0 * factor),
        )


def make_history(root: Path) -> Path:
    """Two sweeps, "old" then "new", of two complete jobs and one failed job each."""
    path = root / "sweep" / "results.sqlite"
    path.parent.mkdir()
    with History(path) as hist:
        add_sweep(hist, path.parent, "old", "aaaa1111", 1.5)
        add_sweep(hist, path.parent, "new", "bbbb2222", 1.0)
    return path


@pytest.fixture
def history_file(tmp_path: Path) -> Path:
    """A history of its own, for tests that change its files or build other reports."""
    return make_history(tmp_path)


class Built(NamedTuple):
    history: Path
    index: Path
    page: str


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Built:
    """The report of the last sweep, built once for the tests that only read it."""
    root = tmp_path_factory.mktemp("built")
    history = make_history(root)
    index = build_report(history, root / "report")
    return Built(history, index, index.read_text())


# --------------------------------------------------------------------------- reading HTML


class Tables(HTMLParser):
    """Cell texts of the body rows of each table with an id; element counts; the number of
    point tooltips (a <title> straight inside a plot marker's <use>)."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: dict[str, list[list[str]]] = {}
        self.tags: dict[str, int] = {}
        self.point_titles = 0
        self.body_attrs: dict[str, str | None] = {}
        self._table: str | None = None
        self._in_body = False
        self._cell: list[str] | None = None
        self._last: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags[tag] = self.tags.get(tag, 0) + 1
        self.point_titles += tag == "title" and self._last == "use"
        self._last = tag
        attributes = dict(attrs)
        if tag == "body":
            self.body_attrs = attributes
        elif tag == "table":
            self._table = attributes.get("id")
        elif tag == "tbody":
            self._in_body = True
        elif tag == "tr" and self._table and self._in_body:
            self.rows.setdefault(self._table, []).append([])
        elif tag == "td" and self._table and self._in_body:
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None:
            self.rows[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tbody":
            self._in_body = False
        elif tag == "table":
            self._table = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def parse(text: str) -> Tables:
    parser = Tables()
    parser.feed(text)
    return parser


# --------------------------------------------------------------------------- content


def test_escapes_data(built: Built) -> None:
    page = built.page
    assert "<script>alert(1)" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &#34;double&#34; &#39;single&#39;" in page
    # The only script is the page's own.
    assert page.count("<script>") == 1 and parse(page).tags["script"] == 1


def test_tables_have_one_row_per_job(built: Built) -> None:
    page = parse(built.page)
    rows = page.rows["metrics"]
    assert [r[:4] for r in rows] == [
        ["copper", "colmap", "1", "complete"],
        ["copper", "unwrap", "1", "complete"],
        ["steel", "colmap", "1", "failed"],
    ]
    # The catalogue's columns, in its order: registered, ATE (mm), diameter error, mesh
    # coverage, panorama area (mm²), panorama coverage, of the wall seen, displacement
    # median and p95 (mm),
    # a profiler's usable rings, profile error (mm) and ring diameter error, total time
    # (s): the "new" sweep's values, converted ("—" where a job has none).
    assert [c.name for c in catalogue.columns()] == [
        "trajectory.registered_fraction",
        "trajectory.ate_rmse_sim3",
        "fit.diameter_error",
        "surface.mesh_coverage",
        "surface.panorama_area",
        "surface.panorama_coverage",
        "surface.panorama_coverage_seen",
        "panorama.displacement_median",
        "panorama.displacement_p95",
        "profile.usable_fraction",
        "profile.error_mean",
        "profile.diameter_error",
        "cost.total_s",
    ]
    assert rows[0][4:] == [
        *["0.95", "1.2", "0.01", "0.8", "2.5e+05", "0.9", "—", "0.4", "1.2"],
        *["—", "0.1", "—", "60"],
    ]
    assert rows[2][4:] == ["—"] * 13
    [failed] = page.rows["failed"]
    assert failed[:4] == ["steel", "colmap", "1", "steel-colmap-1"]
    assert failed[4] == EVIL  # the escaped reason reads back as the original text


def test_header_says_sweep_and_units(built: Built) -> None:
    page = built.page
    assert "<title>BoreBench sweep new</title>" in page
    header = page.split("<h2>")[0]
    assert "bbbb2222" in header and "aaaa1111" not in header
    assert "2 complete, 1 failed" in header and str(built.history) in header
    heads = re.findall(r'<th title="([^"]+)">([^<]+)<br><span class="unit">([^<]*)</span>', page)
    assert heads == [(c.name, c.label, c.display_unit) for c in catalogue.columns()]
    assert {unit for _, _, unit in heads} == {"", "mm", "mm²", "s"}


def test_other_sweep_by_name(history_file: Path, tmp_path: Path) -> None:
    page = parse(build_report(history_file, tmp_path / "report", sweep="old").read_text())
    assert page.rows["metrics"][0][5] == "1.8"  # ATE 1.5 × 1.2 mm


def plots(page: str) -> dict[str, ET.Element]:
    """The page's trend plots by metric; each must be well-formed SVG on its own."""
    found = [ET.fromstring(svg) for svg in re.findall(r"<svg\b.*?</svg>", page, re.S)]
    assert all(svg.get("class") == "trend" for svg in found)
    return {svg.get("data-metric"): svg for svg in found}


SVG = "{http://www.w3.org/2000/svg}"


def series_points(svg: ET.Element, metric: str, k: int) -> list[tuple[float, str]]:
    """(marker y in SVG coordinates, tooltip) of series k of a trend plot."""
    [group] = [g for g in svg.iter(f"{SVG}g") if g.get("id") == f"trend-{metric}-s{k}"]
    return [(float(u.get("y")), u.find(f"{SVG}title").text) for u in group.iter(f"{SVG}use")]


def texts(svg: ET.Element) -> list[str]:
    return [t.text for t in svg.iter(f"{SVG}text")]


def test_trends_have_one_plot_per_metric(built: Built) -> None:
    page = built.page
    found = plots(page)
    assert list(found) == catalogue.trends()
    svg = found["trajectory.ate_rmse_sim3"]
    assert svg.find(f"{SVG}title").text == "trajectory.ate_rmse_sim3"
    # Two series (copper / colmap, copper / unwrap), each a line through the two sweeps,
    # labelled as text in the legend; sweeps under the x axis, the unit up the y axis.
    assert {"copper / colmap", "copper / unwrap", "old", "new", "mm"} <= set(texts(svg))
    colmap = series_points(svg, "trajectory-ate-rmse-sim3", 0)
    assert [tip for _, tip in colmap] == [
        "old @ aaaa1111: copper / colmap = 1.8 mm",
        "new @ bbbb2222: copper / colmap = 1.2 mm",
    ]
    assert colmap[0][0] < colmap[1][0]  # 1.8 mm is drawn above 1.2 mm
    assert len(series_points(svg, "trajectory-ate-rmse-sim3", 1)) == 2
    assert not any(g.get("id", "").endswith("-s2") for g in svg.iter(f"{SVG}g"))
    # A fraction has no unit to show; its caption says what a point is.
    assert "mm" not in texts(found["surface.panorama_coverage"])
    assert "panorama coverage: median over seeds per scene / method, 2 series over 2 sweeps" in (
        page
    )
    # Text is text (svg.fonttype none: no glyph outlines) and every plot's ids are its own.
    assert "DejaVuSans-" not in page
    ids = re.findall(r' id="([^"]+)"', page)
    assert len(ids) == len(set(ids))


def seed_rows() -> list[dict]:
    """Three seeds of s / m in sweeps a and b, one seed of t / m in b, one NULL value."""
    rows = []
    for sweep, values in (("a", (0.001, 0.004, 0.002)), ("b", (0.003, 0.005, 0.0035))):
        rows += [
            {"sweep": sweep, "scene": "s", "method": "m", "git_commit": None, "value": v}
            for v in values
        ]
    rows.append({"sweep": "b", "scene": "t", "method": "m", "git_commit": "c" * 40, "value": 0.01})
    rows.append({"sweep": "b", "scene": "t", "method": "m", "git_commit": None, "value": None})
    return rows


def test_plotted_values_are_the_medians_of_seeds() -> None:
    sweeps, series = trend_series(seed_rows(), "m")
    assert sweeps == ["a", "b"] and list(series) == ["s / m", "t / m"]
    assert [(p.x, p.y) for p in series["s / m"]] == [(0, 2.0), (1, 3.5)]  # mm
    assert [(p.x, p.y) for p in series["t / m"]] == [(1, 10.0)]  # the NULL value is left out
    # A sweep's first known commit names it, whichever series it came with.
    assert series["s / m"][1].tip == "b @ cccccccccc: s / m = 3.5 mm, median of 3 seeds"
    assert series["t / m"][0].tip == "b @ cccccccccc: t / m = 10 mm"
    fig = trend_figure("x", "mm", sweeps, series)
    [ax] = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert list(lines) == ["s / m", "t / m"]
    assert list(lines["s / m"].get_xdata()) == [0, 1]
    assert list(lines["s / m"].get_ydata()) == [2.0, 3.5]
    assert list(lines["t / m"].get_ydata()) == [10.0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b"]
    assert ax.get_ylabel() == "mm"
    svg = ET.fromstring(trend_svg("x", "mm", sweeps, series))
    points = series_points(svg, "x", 0)
    assert [tip for _, tip in points] == [
        "a: s / m = 2 mm, median of 3 seeds",
        "b @ cccccccccc: s / m = 3.5 mm, median of 3 seeds",
    ]
    assert points[0][0] > points[1][0]  # 2 mm below 3.5 mm


def test_plot_edge_cases() -> None:
    # One value: matplotlib opens a range around it.
    sweeps, series = trend_series(seed_rows()[:1], "m")
    svg = ET.fromstring(trend_svg("x<y", "mm", sweeps, series))
    assert svg.get("data-metric") == "x<y" and len(series_points(svg, "x-y", 0)) == 1
    assert "no data" in texts(ET.fromstring(trend_svg("empty", "", [], {})))
    # Hostile and long labels: escaped, shortened in the legend with the whole on hover, and
    # "$" is a dollar, not mathtext (as mathtext, "$\\frac{1$" would not even parse).
    label, math = f"{EVIL} / m", "<b>$\\frac{1$</b>"
    series = {label: [Point(0, 1.0, "tip")], math: [Point(0, 2.0, "tip 2")]}
    text = trend_svg("z", "s", [math], series)
    assert "<script>" not in text and "<b>" not in text
    svg = ET.fromstring(text)
    assert texts(svg).count(math) == 2  # the sweep under the axis, the series in the legend
    legend = [g for g in svg.iter(f"{SVG}g") if g.get("id") == "trend-z-l0"][0]
    assert legend.find(f"{SVG}title").text == label
    assert legend.find(f"{SVG}text").text == label[:27] + "…"
    assert series_points(svg, "z", 0)[0][1] == "tip"
    # A series named with a leading "_" (which matplotlib's legend would leave out) keeps
    # its legend entry, and the entries after it stay with their series.
    series = {"_a / m": [Point(0, 1.0, "a")], "b / m": [Point(0, 2.0, "b")]}
    svg = ET.fromstring(trend_svg("u", "s", ["x"], series))
    legend = {g.get("id"): g.find(f"{SVG}text") for g in svg.iter(f"{SVG}g") if g.get("id")}
    assert [legend["trend-u-l0"].text, legend["trend-u-l1"].text] == ["_a / m", "b / m"]
    # A point matplotlib cannot draw (not finite): every tooltip stays, on the whole line.
    series = {"c / m": [Point(0, 1.0, "one"), Point(1, float("nan"), "two")]}
    svg = ET.fromstring(trend_svg("v", "s", ["x", "y"], series))
    [line] = [g for g in svg.iter(f"{SVG}g") if g.get("id") == "trend-v-s0"]
    assert line.find(f"{SVG}title").text == "one\ntwo"


def test_many_series_and_sweeps() -> None:
    rows = [
        {
            "sweep": f"nightly-{i:03d}",
            "scene": f"scene{k}",
            "method": "m",
            "git_commit": None,
            "value": 0.001 * (i + k),
        }
        for i in range(40)
        for k in range(12)
    ]
    sweeps, series = trend_series(rows, "m")
    fig = trend_figure("many", "mm", sweeps, series)
    [ax] = fig.axes
    assert len(ax.get_xticks()) <= 10  # at most about ten sweep names
    styles = [line.get_linestyle() for line in ax.get_lines()]
    assert styles[:10] == ["-"] * 10 and styles[10:] == ["--"] * 2  # colours repeat, style not
    svg = ET.fromstring(trend_svg("many", "mm", sweeps, series))
    assert sum(1 for u in svg.iter(f"{SVG}use") if u.find(f"{SVG}title") is not None) == 480


def test_thumbnails_are_downscaled_and_rotated(built: Built) -> None:
    out, page = built.index.parent, built.page
    srcs = re.findall(r'<img src="([^"]+)"', page)
    # 2 complete jobs × (panorama, atlas, heatmap); both jobs share one atlas thumbnail.
    assert len(srcs) == 6 and len(set(srcs)) == 5
    for src in srcs:
        image = cv2.imread(str(out / src), cv2.IMREAD_UNCHANGED)
        assert image.shape[:2] == (80, 800), src  # s (1200 or 2400 px) -> 800 px, wide
    pano = cv2.imread(str(out / srcs[0]), cv2.IMREAD_UNCHANGED)
    assert srcs[0].endswith("-panorama.png") and pano.shape[2] == 4  # alpha kept
    # s runs left to right: the synthetic panorama brightens along s.
    assert pano[:, -50:, 0].mean() > pano[:, 50:100, 0].mean() + 100
    assert (pano[:, :50, 3] == 0).all()  # the uncovered start is on the left
    heat = cv2.imread(str(out / srcs[2]))
    # Nearest neighbour: blocks of one colour, so few distinct colours per row.
    assert len(np.unique(heat[40].reshape(-1, 3), axis=0)) <= -(-PANO_SHAPE[0] // 32)


def test_links_to_job_folders(built: Built) -> None:
    out, page = built.index.parent, built.page
    hrefs = re.findall(r'<a href="([^"]+)"', page)
    assert "../sweep/datasets/copper/" in hrefs
    assert "../sweep/runs/new/copper/unwrap/seed1/" in hrefs
    for href in hrefs:
        assert (out / href).is_dir()


def test_self_contained(built: Built) -> None:
    page = built.page
    # SVG namespace names are URIs but nothing is fetched from them.
    names = re.sub(r' xmlns(:\w+)?="http://www\.w3\.org/[^"]+"', "", page)
    assert not re.search(r"https?://|<link|@import|@font-face|<script src", names)
    # The plots' references (markers, clip paths) are all within the page.
    assert re.findall(r'xlink:href="([^#][^"]*)"', page) == []
    assert set(re.findall(r"url\((.)", page)) <= {"#"}


def test_missing_images_do_not_break_the_build(history_file: Path, tmp_path: Path) -> None:
    root = history_file.parent
    (root / "datasets" / "copper" / "truth" / "atlas.png").unlink()
    (root / "runs" / "new" / "copper" / "colmap" / "seed1" / "panorama.png").unlink()
    # Not an image at all: read as missing, with a warning.
    (root / "runs" / "new" / "copper" / "unwrap" / "seed1" / "panorama.png").write_text("junk")
    shutil.rmtree(root / "runs" / "new" / "steel")
    out = tmp_path / "report"
    page = build_report(history_file, out).read_text()
    assert page.count("<img ") == 2  # only the two heatmaps are left
    assert page.count("no panorama.png") == 2 and page.count("no truth/atlas.png") == 2
    # Without a panorama thumbnail to match, the heatmap is still wide and blocky.
    heat = cv2.imread(str(out / re.findall(r'<img src="([^"]+)"', page)[0]))
    assert heat.shape[1] > heat.shape[0]


def test_unknown_sweep(history_file: Path, tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="no sweep 'nope'") as info:
        build_report(history_file, tmp_path / "report", sweep="nope")
    assert str(history_file) in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "report" / "index.html").exists()


def test_missing_history_is_not_created(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="no such results history"):
        build_report(tmp_path / "none.sqlite", tmp_path / "report")
    assert not (tmp_path / "none.sqlite").exists()


def test_rebuild_replaces_index_atomically(history_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    first = build_report(history_file, out).read_text()
    build_report(history_file, out, sweep="old")
    index = build_report(history_file, out)
    assert "BoreBench sweep new" in index.read_text()
    assert sorted(p.name for p in out.iterdir()) == ["img", "index.html"]  # no temp file left
    assert index.read_text() == first  # the same history gives the same page, plots included


def test_report_error_is_a_borebench_error() -> None:
    assert issubclass(ReportError, BoreBenchError)


def test_unknown_trend_metric_is_refused(history_file: Path, tmp_path: Path) -> None:
    with pytest.raises(catalogue.UnknownMetric, match="no.such"):
        build_report(history_file, tmp_path / "report", trend_metrics=["no.such"])
    assert not (tmp_path / "report").exists()


def test_aliases_are_read_as_their_catalogue_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """An older history wrote geometry.completeness for geometry.recall, and names the
    catalogue no longer holds: the report reads the alias as recall and skips the rest."""
    path = tmp_path / "results.sqlite"
    job = {"key": "k", "scene": "s", "method": "m", "seed": 1, "status": "complete"}
    with History(path) as hist:
        old = [("geometry.completeness", 0.7), ("legacy.thing", 5.0)]
        new = [("geometry.recall", 0.8), ("geometry.completeness", 0.8)]  # both: counted once
        for name, metrics in (("old", old), ("new", new)):
            sweep_id = hist.start_sweep(name, {}, git_commit=None)
            rows = [{"name": n, "value": v, "unit": "1"} for n, v in metrics]
            hist.record_job(sweep_id, job, {"metrics": rows})
    recall = catalogue.info("geometry.recall")
    monkeypatch.setattr(catalogue, "columns", lambda: [recall])
    with caplog.at_level(logging.WARNING, logger="bench.report"):
        index = build_report(path, tmp_path / "report", "old", ["geometry.completeness"])
    page = index.read_text()
    assert parse(page).rows["metrics"] == [["s", "m", "1", "complete", "0.7"]]
    assert "legacy.thing" in caplog.text and "legacy.thing" not in page
    [(metric, svg)] = plots(page).items()
    assert metric == "geometry.recall"  # plotted under the catalogue name
    assert [tip for _, tip in series_points(svg, "geometry-recall", 0)] == [
        "old: s / m = 0.7",
        "new: s / m = 0.8",  # not "median of 2 seeds": the alias row of a job is not a seed
    ]


def hostile_history(tmp_path: Path) -> Path:
    """One complete job whose scene, method, sweep, commit, host and folders are hostile."""
    path = tmp_path / "results.sqlite"
    scene, method = EVIL, "$\\frac{1$ <b>"
    dataset, run = tmp_path / "data <&> 'x'", tmp_path / 'run "1" #?'
    write_images(dataset, run)
    with History(path) as hist:
        sweep_id = hist.start_sweep(EVIL, {}, git_commit=EVIL, host=EVIL)
        job = {"key": EVIL, "scene": scene, "method": method, "seed": None}
        job |= {"status": "complete", "dataset_dir": str(dataset), "run_dir": str(run)}
        hist.record_job(sweep_id, job, scores(0.001, 0.9, 0.0004, 60.0))
    return path


def test_hostile_names_are_escaped(tmp_path: Path) -> None:
    index = build_report(hostile_history(tmp_path), tmp_path / "report")
    page = index.read_text()
    assert "<script>alert" not in page and "<b>" not in page
    parsed = parse(page)
    assert parsed.tags["script"] == 1 and "b" not in parsed.tags
    assert parsed.rows["metrics"][0][:4] == [EVIL, "$\\frac{1$ <b>", "", "complete"]
    title = re.search(r"<title>(.*?)</title>", page).group(1)
    assert html.unescape(title) == f"BoreBench sweep {EVIL}"
    # In the plots (legend text, point tooltips) too, and the page is still well-formed SVG.
    svg = plots(page)["trajectory.ate_rmse_sim3"]
    label = f"{EVIL} / $\\frac{{1$ <b>"
    [(_, tip)] = series_points(svg, "trajectory-ate-rmse-sim3", 0)
    assert tip == f"{EVIL} @ {EVIL[:10]}: {label} = 1 mm"
    [legend] = [
        g for g in svg.iter(f"{SVG}g") if g.get("id") == "trend-trajectory-ate-rmse-sim3-l0"
    ]
    assert legend.find(f"{SVG}title").text == label
    # Links and image names: quoted, and they still lead to the folders and thumbnails.
    hrefs = re.findall(r'<a href="([^"]+)"', page)
    srcs = re.findall(r'<img src="([^"]+)"', page)
    assert len(hrefs) == 2 and len(srcs) == 3
    for href in hrefs:
        assert (index.parent / urllib.parse.unquote(html.unescape(href))).is_dir()
    for src in srcs:
        assert (index.parent / urllib.parse.unquote(html.unescape(src))).is_file()


# --------------------------------------------------------------------------- real browser


def chromium(*args: str, profile: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("chromium")
    if exe is None:
        pytest.skip("chromium not installed: run scripts/setup.sh")
    command = [
        exe,
        "--headless",
        "--no-sandbox",  # the tests may run as root, where the sandbox refuses to start
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        *args,
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr[-2000:]
    return result


def test_renders_in_chromium(built: Built, tmp_path: Path) -> None:
    url = built.index.resolve().as_uri()
    dom = chromium(
        "--virtual-time-budget=5000", "--dump-dom", url, profile=tmp_path / "profile1"
    ).stdout
    page = parse(dom)
    assert len(page.rows["metrics"]) == 3 and len(page.rows["failed"]) == 1
    # One plot per trend metric, a tooltip per point: 2 series through 2 sweeps in each.
    assert page.tags.get("svg") == len(catalogue.trends())
    assert page.point_titles == 4 * len(catalogue.trends())
    assert page.tags.get("img") == 6
    # Set by the page's script on window load: every image decoded.
    assert page.body_attrs.get("data-images-total") == "6"
    assert page.body_attrs.get("data-images-loaded") == "6"
    assert "alert(1)" not in dom.replace("&lt;script&gt;alert(1)", "")

    shot = tmp_path / "shot.png"
    chromium(f"--screenshot={shot}", "--window-size=1280,2000", url, profile=tmp_path / "profile2")
    image = cv2.imread(str(shot))
    assert image is not None and image.shape[:2] == (2000, 1280)
    assert image.std() > 20
    assert (image.min(axis=2) < 200).mean() > 0.02  # text, plots and thumbnails, not a blank page
