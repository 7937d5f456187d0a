"""Laser-profile metrics: ring diameter and ovality, stripe extraction error, angles.
Pure functions on arrays; no file I/O (the GOM-style deviations are bench/geometry.py's).

The ring's own size is measured by one fit, the same for the truth's lit curve and for
the method's profile points, so a dent or a hole biases both alike and the difference is
the method's error.
"""

from __future__ import annotations

import math

import numpy as np


def plane_coordinates(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(2-D coordinates in the best-fit plane, the plane's origin, its unit normal)."""
    origin = points.mean(0)
    _, _, vt = np.linalg.svd(points - origin, full_matrices=False)
    return (points - origin) @ vt[:2].T, origin, vt[2]


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (Kåsa) circle: centre and radius."""
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy**2).sum(1)
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([cx, cy]), float(math.sqrt(c + cx**2 + cy**2))


def fit_ellipse_axes(xy: np.ndarray) -> tuple[float, float]:
    """Full major and minor axis lengths of the least-squares conic through the points
    (a general conic normalised by its constant term: fine for rings around the origin)."""
    centre, _ = fit_circle(xy)
    x, y = (xy - centre).T
    design = np.column_stack([x * x, x * y, y * y, x, y])
    (a, b, c, d, e), *_ = np.linalg.lstsq(design, np.ones(len(x)), rcond=None)
    m = np.array([[a, b / 2], [b / 2, c]])
    # Centre of the conic, then its value there gives the scale of the quadratic form.
    x0 = np.linalg.solve(2 * m, -np.array([d, e]))
    k = 1 + x0 @ m @ x0
    eig = np.linalg.eigvalsh(m / k)
    if np.any(eig <= 0):
        raise ValueError("the points do not lie on an ellipse")
    semi = 1 / np.sqrt(eig)
    return float(2 * semi.max()), float(2 * semi.min())


def ring_size(points: np.ndarray) -> dict[str, float]:
    """Diameter (of the least-squares circle) and ovality ((Dmax − Dmin) / Dmean of the
    ellipse) of one ring of 3-D points lying near a plane."""
    xy, _, _ = plane_coordinates(points)
    _, radius = fit_circle(xy)
    major, minor = fit_ellipse_axes(xy)
    return {"diameter": 2 * radius, "ovality": (major - minor) / ((major + minor) / 2)}


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each 2-D point to a polyline (its consecutive vertices joined)."""
    if len(polyline) < 2 or len(points) == 0:
        return np.full(len(points), np.nan)
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    length2 = np.maximum((ab**2).sum(1), 1e-18)
    out = np.empty(len(points))
    for start in range(0, len(points), 512):  # bounded memory: points × segments
        p = points[start : start + 512, None, :]
        t = np.clip(((p - a) * ab).sum(2) / length2, 0, 1)
        foot = a + t[..., None] * ab
        out[start : start + 512] = np.sqrt(((p - foot) ** 2).sum(2)).min(1)
    return out


def visible_runs(pixels: np.ndarray, visible: np.ndarray, max_gap_px: float) -> list[np.ndarray]:
    """The truth curve's visible stretches as polylines, cut where it is hidden or jumps
    (an occluding edge), so that no segment bridges a gap."""
    runs, current = [], []
    for p, v in zip(pixels, visible, strict=True):
        if v and (not current or np.hypot(*(p - current[-1])) <= max_gap_px):
            current.append(p)
            continue
        if len(current) >= 2:
            runs.append(np.array(current))
        current = [p] if v else []
    if len(current) >= 2:
        runs.append(np.array(current))
    return runs


def extraction_errors(
    found: np.ndarray, truth_pixels: np.ndarray, truth_visible: np.ndarray, max_gap_px: float = 8
) -> np.ndarray:
    """Distance (px) of each extracted stripe pixel to the truth stripe's projection."""
    runs = visible_runs(truth_pixels, truth_visible, max_gap_px)
    if not runs or len(found) == 0:
        return np.full(len(found), np.nan)
    return np.min([distance_to_polyline(found, run) for run in runs], axis=0)


def axis_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions (rad)."""
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.acos(max(-1.0, min(1.0, c)))


def footprint(kind: str, size: dict) -> tuple[float, float]:
    """Extent (m) of a machined hole or slot along s and around the wall (a slot's
    orientation: 0 = along s, π/2 = around the pipe)."""
    if kind == "hole":
        return size["diameter"], size["diameter"]
    length, width, a = size["length"], size["width"], size.get("orientation", 0.0)
    along = abs(length * math.cos(a)) + abs(width * math.sin(a))
    around = abs(length * math.sin(a)) + abs(width * math.cos(a))
    return along, around


def chord_around(kind: str, size: dict, x: np.ndarray) -> np.ndarray:
    """Extent (m) around the wall of a hole's or slot's outline at offsets x (m) along s
    from its centre: what a ring crossing there sees of it (0 where it misses). A slot is
    the simulator's stadium: a segment of length − width, orientation 0 along s, with
    round ends of the width."""
    x = np.atleast_1d(np.asarray(x, float))
    if kind == "hole":
        r = size["diameter"] / 2
        return 2 * np.sqrt(np.clip(r * r - x * x, 0, None))
    half = max(0.0, (size["length"] - size["width"]) / 2)
    w = size["width"] / 2
    a = size.get("orientation", 0.0)
    t = np.linspace(-half, half, 401)
    cx, cy = t * math.cos(a), t * math.sin(a)
    reach = w * w - (x[:, None] - cx[None]) ** 2  # discs along the segment the ring meets
    inside = reach >= 0
    root = np.sqrt(np.where(inside, reach, 0))
    lo = np.where(inside, cy - root, np.inf).min(1)
    hi = np.where(inside, cy + root, -np.inf).max(1)
    return np.where(hi > lo, hi - lo, 0.0)


def match_defects(
    expected: list[dict],
    found_s: np.ndarray,
    found_u: np.ndarray,
    found_extent: np.ndarray,
    perimeter: float,
    margin: float,
    max_slope: float = 1.5,
) -> list[dict]:
    """Each expected defect ({"type", "s", "u", "along", "around"} and its size fields:
    diameter, or length, width, orientation; m) with the found runs whose centre lies in
    its footprint widened by `margin`: found or not, and its size around the wall as the
    rings saw it. Each run is compared with the true outline's extent around at its own
    s (`chord_around`: a ring crossing a 45° slot sees width / sin 45°, not the slot's
    whole span around); the size error is the median |measured − true| over the rings
    crossing where that extent changes by at most `max_slope` per unit of s, all
    crossing rings where none did. Where it changes fast, a ring's extent depends on
    where across the stripe's width (0.3 mm on stainless-80mm) the light is lost, not on
    the defect's size: 1.5 is a circle's chord at 80 % of its diameter, so for holes this
    is the rings whose chord is at least 80 % of the diameter; a slot around the pipe
    keeps the rings clear of its round ends."""
    out = []
    for d in expected:
        du = np.abs((found_u - d["u"] + perimeter / 2) % perimeter - perimeter / 2)
        hit = (np.abs(found_s - d["s"]) <= d["along"] / 2 + margin) & (
            du <= d["around"] / 2 + margin
        )
        row = {**d, "found": bool(hit.any()), "runs": int(hit.sum())}
        if hit.any():
            x = found_s[hit] - d["s"]
            true = chord_around(d["type"], d, x)
            use = extent_slope(d, x) <= max_slope
            if not use.any():
                use = np.ones(len(true), bool)
            err = found_extent[hit][use] - true[use]
            row["measured_around"] = float(found_extent[hit].max())
            row["size_error"] = float(np.median(np.abs(err)))
            row["size_error_signed"] = float(np.median(err))
            row["rings_compared"] = int(use.sum())
            row["measured_along"] = float(np.ptp(found_s[hit]))
        out.append(row)
    return out


def extent_slope(defect: dict, x: np.ndarray, step: float = 1e-5) -> np.ndarray:
    """|d extent around / d s| of a defect's outline at offsets x (m) along s; inf where
    a ring there misses it."""
    lo = chord_around(defect["type"], defect, x - step)
    hi = chord_around(defect["type"], defect, x + step)
    mid = chord_around(defect["type"], defect, x)
    slope = np.abs(hi - lo) / (2 * step)
    return np.where((mid > 0) & (lo > 0) & (hi > 0), slope, np.inf)
