"""Panorama fidelity: register a panorama to the truth atlas, then measure what is left.

Both images are in (s, θ) (DESIGN.md); the pipeline cannot know the truth's origin, so a
global shift in s and θ is free. Images are compared after local contrast normalisation
(subtract a local mean, divide by a local deviation) because the atlas is albedo and the
panorama is lit by LEDs. Matching takes the largest |correlation|: on a metal the atlas
(albedo) and the picture are of opposite polarity — bare metal is bright albedo but
reflects the LEDs away from the lens, a dull oxide film is darker albedo but scatters
light back. The residual displacement field comes from block matching patches on a grid
(sub-pixel peak), with the median displacement — the best global shift — removed.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np


def grey(image: np.ndarray) -> np.ndarray:
    img = image[..., :3].astype(np.float32) / 255.0
    return img @ np.array([0.2126, 0.7152, 0.0722], np.float32)


def normalise_local(g: np.ndarray, sigma: float, mask: np.ndarray | None = None) -> np.ndarray:
    """(g - local mean) / local deviation, over a Gaussian window of `sigma` pixels."""
    w = np.ones_like(g) if mask is None else mask.astype(np.float32)
    blur = lambda x: cv2.GaussianBlur(x, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)  # noqa: E731
    norm = np.maximum(blur(w), 1e-6)
    mean = blur(g * w) / norm
    var = blur(((g - mean) ** 2) * w) / norm
    out = (g - mean) / np.sqrt(var + 1e-4)
    return (out * w).astype(np.float32)


def resample_to(atlas: np.ndarray, atlas_px_per_m: float, px_per_m: float, width_px: int):
    """An atlas at another pixel pitch along s and another column count around."""
    rows = int(round(atlas.shape[0] * px_per_m / atlas_px_per_m))
    interp = cv2.INTER_AREA if px_per_m < atlas_px_per_m else cv2.INTER_LINEAR
    return cv2.resize(atlas, (width_px, rows), interpolation=interp)


def _wrap_columns(img: np.ndarray, extra: int) -> np.ndarray:
    return np.concatenate([img, img[:, :extra]], axis=1)


def _small(x: np.ndarray, factor: int) -> np.ndarray:
    size = (max(1, x.shape[1] // factor), max(1, x.shape[0] // factor))
    return cv2.resize(x, size, interpolation=cv2.INTER_AREA)


def _masked_match(search: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Normalised correlation counting only the template's non-zero (covered) pixels."""
    mask = (np.abs(template) > 0).astype(np.float32)
    score = cv2.matchTemplate(search, template, cv2.TM_CCORR_NORMED, mask=mask)
    return np.nan_to_num(score, nan=0.0, posinf=0.0, neginf=0.0)


def global_shift(pano: np.ndarray, atlas: np.ndarray, factor: int = 4) -> tuple[int, int, float]:
    """Atlas (row, column) where the panorama's pixel (0, 0) lands, and the peak NCC.

    Coarse search over every s shift and every θ shift (columns wrap around the pipe),
    then refinement at full resolution. Inputs are normalised images of equal width, zero
    where there is nothing to match; the panorama may hang over the atlas's ends.
    """
    margin = pano.shape[0]
    padded = np.pad(atlas, ((margin, margin), (0, 0)))
    p, a = _small(pano, factor), _small(padded, factor)
    score = np.abs(_masked_match(_wrap_columns(a, p.shape[1] - 1), p))
    r, c = np.unravel_index(int(np.argmax(score)), score.shape)
    # Refine around the coarse peak at full resolution.
    r0, c0, pad = r * factor, c * factor, 2 * factor
    lo, hi = max(0, r0 - pad), min(padded.shape[0], r0 + pano.shape[0] + pad)
    search = _wrap_columns(padded, pano.shape[1] + 2 * pad)
    search = np.roll(search, -(c0 - pad), axis=1)[lo:hi, : pano.shape[1] + 2 * pad]
    fine = _masked_match(search, pano)
    fr, fc = np.unravel_index(int(np.argmax(np.abs(fine))), fine.shape)
    return int(lo + fr) - margin, int((c0 - pad + fc) % atlas.shape[1]), float(fine[fr, fc])


def aligned_atlas(atlas: np.ndarray, shift: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """The part of the atlas under the panorama after the shift (columns wrap); zero past
    the atlas's ends."""
    r, c = shift
    out = np.zeros(tuple(shape[:2]) + atlas.shape[2:], atlas.dtype)
    lo, hi = max(r, 0), min(r + shape[0], atlas.shape[0])
    if hi > lo:
        out[lo - r : hi - r] = atlas[lo:hi]
    return np.roll(out, -c, axis=1)


def placed_on_atlas(pano: np.ndarray, shift: tuple[int, int], shape: tuple[int, int]):
    """The panorama image laid on the atlas grid at the shift (the inverse of
    `aligned_atlas`); atlas pixels it does not reach are zero."""
    r, c = shift
    out = np.zeros(tuple(shape[:2]) + pano.shape[2:], pano.dtype)
    lo, hi = max(r, 0), min(r + pano.shape[0], shape[0])
    if hi > lo:
        out[lo:hi] = pano[lo - r : hi - r]
    return np.roll(out, c, axis=1)


@dataclass
class Displacements:
    rows: np.ndarray  # patch centre rows (panorama px)
    cols: np.ndarray
    d_row: np.ndarray  # displacement along s (px), best global shift removed
    d_col: np.ndarray  # displacement around (px)
    peak: np.ndarray  # NCC of the match


def _subpixel(score: np.ndarray, r: int, c: int) -> tuple[float, float]:
    def vertex(m, z, p):
        den = m - 2 * z + p
        return 0.0 if abs(den) < 1e-12 else 0.5 * (m - p) / den

    dr = vertex(score[r - 1, c], score[r, c], score[r + 1, c]) if 0 < r < score.shape[0] - 1 else 0
    dc = vertex(score[r, c - 1], score[r, c], score[r, c + 1]) if 0 < c < score.shape[1] - 1 else 0
    return r + dr, c + dc


def patch_displacements(
    pano: np.ndarray,
    mask: np.ndarray,
    atlas: np.ndarray,
    patch: int = 48,
    stride: int = 32,
    search: int = 10,
    min_peak: float = 0.5,
    polarity: float = 1.0,
) -> Displacements:
    """Block-match patches of the panorama in the aligned atlas (both normalised);
    `polarity` -1 matches a panorama whose contrast is the atlas's inverted."""
    out = {k: [] for k in ("rows", "cols", "d_row", "d_col", "peak")}
    h, w = pano.shape
    half = patch // 2
    padded = cv2.copyMakeBorder(
        atlas, search, search, search + half, search + half, cv2.BORDER_WRAP
    )
    for r in range(half, h - half, stride):
        for c in range(half, w - half + 1, stride):
            sl = (slice(r - half, r + half), slice(c - half, c + half))
            if mask[sl].mean() < 0.95 or pano[sl].std() < 0.3:
                continue
            region = padded[r - half : r + half + 2 * search, c : c + patch + 2 * search]
            score = cv2.matchTemplate(region, pano[sl], cv2.TM_CCOEFF_NORMED) * polarity
            pr, pc = np.unravel_index(int(np.argmax(score)), score.shape)
            if score[pr, pc] < min_peak:
                continue
            sr, sc = _subpixel(score, pr, pc)
            out["rows"].append(r)
            out["cols"].append(c)
            out["d_row"].append(sr - search)
            out["d_col"].append(sc - search)
            out["peak"].append(float(score[pr, pc]))
    arr = {k: np.array(v, dtype=np.float64) for k, v in out.items()}
    if len(arr["d_row"]):
        arr["d_row"] -= np.median(arr["d_row"])
        arr["d_col"] -= np.median(arr["d_col"])
    return Displacements(**arr)


def median_filtered(disp: Displacements, stride: int, width: int, k: int = 3) -> Displacements:
    """The displacement field with each patch's value replaced by the median over its
    k × k neighbourhood of patches (columns wrap around the pipe).

    A panorama's geometric errors come from poses and the fitted surface and vary over
    a strip's length; the matching noise of single patches (large on shiny, dimly lit
    walls) does not, so the median keeps the first and suppresses the second."""
    if not len(disp.rows):
        return disp
    ri = np.round(disp.rows / stride).astype(int)
    ci = np.round(disp.cols / stride).astype(int)
    n_cols = int(np.ceil(width / stride)) + 1
    grid = np.full((2, ri.max() + 1, n_cols), np.nan)
    grid[0, ri, ci], grid[1, ri, ci] = disp.d_row, disp.d_col
    h, n_rows = k // 2, grid.shape[1]
    # Every k × k neighbour as a shifted copy of the grid: NaN past the ends along s,
    # wrapped around the pipe.
    padded = np.pad(grid, ((0, 0), (h, h), (0, 0)), constant_values=np.nan)
    shifted = [
        np.roll(padded, -dc, axis=2)[:, h + dr : h + dr + n_rows]
        for dr in range(-h, h + 1)
        for dc in range(-h, h + 1)
    ]
    with warnings.catch_warnings():  # cells with no patch at all stay NaN, unread
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nanmedian(np.stack(shifted), axis=0)
    return Displacements(disp.rows, disp.cols, median[0, ri, ci], median[1, ri, ci], disp.peak)


def ncc(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """Zero-mean normalised cross-correlation of two images over a mask."""
    x, y = a[mask].astype(np.float64), b[mask].astype(np.float64)
    if len(x) < 2:
        return float("nan")
    x, y = x - x.mean(), y - y.mean()
    return float((x @ y) / max(np.sqrt((x @ x) * (y @ y)), 1e-12))
