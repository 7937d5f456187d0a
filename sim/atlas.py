"""The (s, θ) wall mapping shared by the truth atlas and every panorama (DESIGN.md).

Pixel (row i, column j) has its centre at s = s_start + (i + 0.5) / px_per_m and at the
perimeter fraction f = (j + 0.5) / width_px of that row's section, counted from θ = 0 (the
top) clockwise looking along +s. For round sections f = θ / 2π; for box sections f is the
perimeter position over the perimeter. Rows whose section is smaller than the largest (a
reducer) span their own perimeter, and ``perimeter_m`` holds the largest.

Section-plane coordinates are (x, y) = (right, up): the direction at θ is
cos θ · up + sin θ · right, with right = tangent × up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formats.grid import SThetaGrid


@dataclass(frozen=True)
class AtlasGrid:
    """Texel grid of a wall atlas or panorama."""

    px_per_m: float
    s_start: float
    height_px: int  # rows, along s
    width_px: int  # columns, around the wall
    perimeter_m: float  # largest perimeter
    row_perimeter: np.ndarray  # (height_px,) perimeter of each row's section, m
    section: str  # "round" | "box"

    def row_s(self) -> np.ndarray:
        """s of each row centre (m)."""
        return self.s_start + (np.arange(self.height_px) + 0.5) / self.px_per_m

    def col_fraction(self) -> np.ndarray:
        """Perimeter fraction of each column centre, in [0, 1)."""
        return (np.arange(self.width_px) + 0.5) / self.width_px

    def to_json(self, **extra) -> dict:
        """The grid's json (formats.grid), with `extra` fields."""
        grid = SThetaGrid(
            self.px_per_m,
            self.s_start,
            self.perimeter_m,
            self.width_px,
            self.height_px,
            self.section,
        )
        return grid.to_json(**extra)


def box_perimeter(width: float, height: float) -> float:
    return 2.0 * (width + height)


def box_point(fraction: np.ndarray, width: float, height: float) -> np.ndarray:
    """Section-plane points (x right, y up) at perimeter fractions of a w × h box.

    The perimeter starts at the top centre and runs clockwise (toward +x).
    """
    w2, h2 = width / 2, height / 2
    p = np.mod(np.asarray(fraction, dtype=np.float64), 1.0) * box_perimeter(width, height)
    out = np.empty(p.shape + (2,))
    # Piece boundaries along the perimeter: top-right half, right, bottom, left, top-left half.
    b1, b2, b3, b4 = w2, w2 + height, w2 + height + width, w2 + 2 * height + width
    pieces = [
        (p < b1, lambda q: (q, np.full_like(q, h2))),
        ((p >= b1) & (p < b2), lambda q: (np.full_like(q, w2), h2 - (q - b1))),
        ((p >= b2) & (p < b3), lambda q: (w2 - (q - b2), np.full_like(q, -h2))),
        ((p >= b3) & (p < b4), lambda q: (np.full_like(q, -w2), -h2 + (q - b3))),
        (p >= b4, lambda q: (-w2 + (q - b4), np.full_like(q, h2))),
    ]
    for mask, f in pieces:
        x, y = f(p[mask])
        out[mask, 0], out[mask, 1] = x, y
    return out


def box_normal(fraction: np.ndarray, width: float, height: float) -> np.ndarray:
    """Outward section-plane normals (x right, y up) at perimeter fractions of a box."""
    pts = box_point(fraction, width, height)
    n = np.zeros_like(pts)
    on_side = np.abs(np.abs(pts[..., 0]) - width / 2) < np.abs(np.abs(pts[..., 1]) - height / 2)
    n[..., 0] = np.where(on_side, np.sign(pts[..., 0]), 0.0)
    n[..., 1] = np.where(on_side, 0.0, np.sign(pts[..., 1]))
    return n


def box_fraction_of_theta(theta: np.ndarray, width: float, height: float) -> np.ndarray:
    """Perimeter fraction where the ray from the centre at angle θ meets a w × h box."""
    theta = np.asarray(theta, dtype=np.float64)
    x, y = np.sin(theta), np.cos(theta)
    t = np.minimum(
        np.where(np.abs(x) > 1e-15, (width / 2) / np.maximum(np.abs(x), 1e-15), np.inf),
        np.where(np.abs(y) > 1e-15, (height / 2) / np.maximum(np.abs(y), 1e-15), np.inf),
    )
    return box_fraction_of_point(x * t, y * t, width, height)


def box_fraction_of_point(x: np.ndarray, y: np.ndarray, width: float, height: float) -> np.ndarray:
    """Perimeter fraction of section-plane points on (or projected radially onto) the box."""
    w2, h2 = width / 2, height / 2
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    # Which side: compare against the box's own diagonal.
    side_lr = np.abs(x) * h2 >= np.abs(y) * w2
    # Scale the point radially onto the box before measuring the perimeter position.
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(side_lr, w2 / np.abs(x), h2 / np.abs(y))
    xs, ys = x * scale, y * scale
    per = box_perimeter(width, height)
    p = np.select(
        [
            ~side_lr & (ys > 0) & (xs >= 0),
            side_lr & (xs > 0),
            ~side_lr & (ys < 0),
            side_lr & (xs < 0),
        ],
        [xs, w2 + (h2 - ys), w2 + height + (w2 - xs), w2 + height + width + (ys + h2)],
        default=w2 + 2 * height + width + (xs + w2),
    )
    return np.mod(p / per, 1.0)


def fraction_of_theta(section: str, theta: np.ndarray, width: float, height: float) -> np.ndarray:
    """Perimeter fraction of angle θ: θ / 2π for round sections, the ray hit for boxes."""
    if section == "round":
        return np.mod(np.asarray(theta, dtype=np.float64) / (2 * math.pi), 1.0)
    return box_fraction_of_theta(theta, width, height)
