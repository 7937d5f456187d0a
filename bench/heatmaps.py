"""Heatmaps of a score on the unwrapped wall, for people and the report.

`write_heatmaps` draws what `bench.score.score` returns: the panorama's displacement
field (one cell per matched patch) and the geometry errors (completeness of the true
wall, accuracy of the reconstruction), each on the (s, θ) wall.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from formats.images import write_png
from formats.layout import RUN

from .truth import Truth


def heat_rgb(grid: np.ndarray, full: float, empty: tuple[int, int, int] = (0, 0, 0)) -> np.ndarray:
    """RGB image of a grid of values (NaN = empty): 0 dark, `full` and more brightest
    (OpenCV's inferno)."""
    import cv2

    level = np.clip(np.nan_to_num(grid / full, nan=0.0), 0, 1)
    bgr = cv2.applyColorMap(np.round(level * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    rgb[np.isnan(grid)] = empty
    return rgb


def displacement_image(disp, mag: np.ndarray, shape, stride: int, full_mm: float = 1.0):
    """The displacement magnitude of each matched patch over the panorama's (s, θ) grid,
    one cell per patch: black where no patch matched, brightest at full_mm."""
    grid = np.full((int(np.ceil(shape[0] / stride)), int(np.ceil(shape[1] / stride))), np.nan)
    grid[(disp.rows // stride).astype(int), (disp.cols // stride).astype(int)] = mag * 1e3
    return heat_rgb(grid, full_mm)


def wall_grid(truth: Truth, points: np.ndarray, values: np.ndarray, s_range, shape):
    """Mean of values binned on the unwrapped wall (rows: s, columns: θ); NaN = none."""
    s = truth.project_to_centreline(points)
    th = np.mod(truth.theta_of(points), 2 * math.pi)
    rows, cols = shape
    r = ((s - s_range[0]) / (s_range[1] - s_range[0]) * rows).astype(int)
    c = np.minimum((th / (2 * math.pi) * cols).astype(int), cols - 1)
    ok = (r >= 0) & (r < rows)
    total = np.zeros(shape)
    count = np.zeros(shape)
    np.add.at(total, (r[ok], c[ok]), values[ok])
    np.add.at(count, (r[ok], c[ok]), 1)
    with np.errstate(invalid="ignore"):
        return total / count


def geometry_image(truth: Truth, result, s_range, tau: float) -> np.ndarray:
    """Two unwrapped-wall panels side by side: completeness (truth wall → reconstruction)
    and accuracy (|deviation| of the reconstruction); 0 (dark) to 2τ (bright yellow),
    grey where there is nothing."""
    perimeter = float(np.median(truth.perimeters()))
    cols = int(np.clip(perimeter / (2 * tau), 90, 720))  # cells of about 2τ: several samples each
    rows = max(10, min(2000, int(cols * (s_range[1] - s_range[0]) / perimeter)))
    panels = []
    for pts, vals in (
        (result.wall, result.completeness),
        (result.points, np.abs(result.deviation)),
    ):
        grid = wall_grid(truth, pts, vals, s_range, (rows, cols))
        panels.append(heat_rgb(grid, 2 * tau, empty=(128, 128, 128)))
    gap = np.full((rows, 8, 3), 255, np.uint8)
    return np.concatenate([panels[0], gap, panels[1]], axis=1)


def write_heatmaps(folder: Path, truth: Truth, scored) -> list[Path]:
    """The heatmaps of a score into `folder` (RUN's names); the files written."""
    written = []
    if scored.displacement is not None:
        disp, mag, shape = scored.displacement
        path = Path(folder) / RUN.displacement_heatmap
        write_png(path, displacement_image(disp, mag, shape, 32))
        written.append(path)
    if scored.geometry is not None:
        path = Path(folder) / RUN.geometry_heatmap
        write_png(path, geometry_image(truth, scored.geometry, scored.s_range, scored.tau))
        written.append(path)
    return written
