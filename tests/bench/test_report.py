"""The static HTML sweep report: content, escaping, thumbnails, and rendering in real Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from bench.history import History
from bench.report import DEFAULT_TRENDS, ReportError, build_report, svg_line_plot, trend_series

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


@pytest.fixture
def history_file(tmp_path: Path) -> Path:
    """Two sweeps, "old" then "new", of two complete jobs and one failed job each."""
    path = tmp_path / "sweep" / "results.sqlite"
    path.parent.mkdir()
    with History(path) as hist:
        add_sweep(hist, path.parent, "old", "aaaa1111", 1.5)
        add_sweep(hist, path.parent, "new", "bbbb2222", 1.0)
    return path


# --------------------------------------------------------------------------- reading HTML


class Tables(HTMLParser):
    """Cell texts of the body rows of each table with an id; img, svg and element counts."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: dict[str, list[list[str]]] = {}
        self.tags: dict[str, int] = {}
        self.body_attrs: dict[str, str | None] = {}
        self._table: str | None = None
        self._in_body = False
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags[tag] = self.tags.get(tag, 0) + 1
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


def test_escapes_data(history_file: Path, tmp_path: Path) -> None:
    page = build_report(history_file, tmp_path / "report").read_text()
    assert "<script>alert(1)" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &quot;double&quot; &#x27;single&#x27;" in (
        page
    )
    # The only script is the page's own.
    assert page.count("<script>") == 1


def test_tables_have_one_row_per_job(history_file: Path, tmp_path: Path) -> None:
    page = parse(build_report(history_file, tmp_path / "report").read_text())
    rows = page.rows["metrics"]
    assert [r[:4] for r in rows] == [
        ["copper", "colmap", "1", "complete"],
        ["copper", "unwrap", "1", "complete"],
        ["steel", "colmap", "1", "failed"],
    ]
    # registered, ATE (mm), pano coverage, disp median (mm), p95 (mm), mesh coverage,
    # area (mm²), diameter error, total time (s): the "new" sweep's values, converted.
    assert rows[0][4:] == ["0.95", "1.2", "0.9", "0.4", "1.2", "0.8", "2.5e+05", "0.01", "60"]
    assert rows[2][4:] == ["—"] * 9
    [failed] = page.rows["failed"]
    assert failed[:4] == ["steel", "colmap", "1", "steel-colmap-1"]
    assert failed[4] == EVIL  # the escaped reason reads back as the original text


def test_header_says_sweep_and_units(history_file: Path, tmp_path: Path) -> None:
    page = build_report(history_file, tmp_path / "report").read_text()
    assert "<title>BoreBench sweep new</title>" in page
    assert "bbbb2222" in page and "aaaa1111" not in page.split("<h2>")[0]
    for unit in ("mm", "mm²", "s"):
        assert f'<span class="unit">{unit}</span>' in page


def test_other_sweep_by_name(history_file: Path, tmp_path: Path) -> None:
    page = parse(build_report(history_file, tmp_path / "report", sweep="old").read_text())
    assert page.rows["metrics"][0][5] == "1.8"  # ATE 1.5 × 1.2 mm


def test_trends_have_one_plot_per_metric(history_file: Path, tmp_path: Path) -> None:
    page = build_report(history_file, tmp_path / "report").read_text()
    plots = re.findall(r'<svg class="trend" data-metric="([^"]+)".*?</svg>', page, re.S)
    assert plots == list(DEFAULT_TRENDS)
    ate = re.search(r'<svg class="trend" data-metric="trajectory.ate_rmse_sim3".*?</svg>', page)
    svg = ate.group(0)
    # Two series (copper / colmap, copper / unwrap), each a line through the two sweeps.
    assert svg.count("<polyline") == 2
    assert svg.count("<circle") == 4
    assert "<title>old @ aaaa1111: copper / colmap = 1.8 mm</title>" in svg
    assert "<title>new @ bbbb2222: copper / colmap = 1.2 mm</title>" in svg


def test_svg_plot_helpers() -> None:
    rows = [
        {"sweep": "a", "scene": "s", "method": "m", "git_commit": None, "value": 0.001},
        {"sweep": "a", "scene": "s", "method": "m", "git_commit": None, "value": 0.003},
        {"sweep": "b", "scene": "s", "method": "m", "git_commit": None, "value": None},
    ]
    sweeps, series = trend_series(rows, "m")
    assert sweeps == ["a", "b"]
    [(label, points)] = series.items()
    assert label == "s / m" and [(p.x, p.y) for p in points] == [(0, 2.0)]  # median of seeds
    assert "median of 2 seeds" in points[0].tip
    svg = svg_line_plot("x<y", "mm", sweeps, series)  # one value: no division by zero
    assert svg.startswith("<svg") and svg.endswith("</svg>") and "x&lt;y" in svg
    assert "no data" in svg_line_plot("empty", "", [], {})


def test_thumbnails_are_downscaled_and_rotated(history_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    page = build_report(history_file, out).read_text()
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


def test_links_to_job_folders(history_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    page = build_report(history_file, out).read_text()
    hrefs = re.findall(r'<a href="([^"]+)"', page)
    assert "../sweep/datasets/copper/" in hrefs
    assert "../sweep/runs/new/copper/unwrap/seed1/" in hrefs
    for href in hrefs:
        assert (out / href).is_dir()


def test_self_contained(history_file: Path, tmp_path: Path) -> None:
    page = build_report(history_file, tmp_path / "report").read_text()
    assert not re.search(r"https?://|<link|@import|@font-face|<script src", page)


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
    build_report(history_file, out, sweep="old")
    index = build_report(history_file, out)
    assert "BoreBench sweep new" in index.read_text()
    assert sorted(p.name for p in out.iterdir()) == ["img", "index.html"]  # no temp file left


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


def test_renders_in_chromium(history_file: Path, tmp_path: Path) -> None:
    index = build_report(history_file, tmp_path / "report")
    url = index.resolve().as_uri()
    dom = chromium(
        "--virtual-time-budget=5000", "--dump-dom", url, profile=tmp_path / "profile1"
    ).stdout
    page = parse(dom)
    assert len(page.rows["metrics"]) == 3 and len(page.rows["failed"]) == 1
    assert page.tags.get("svg") == len(DEFAULT_TRENDS)
    assert page.tags.get("polyline") == 2 * len(DEFAULT_TRENDS)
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
