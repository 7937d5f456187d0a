"""Stage: weighted stitching of the unwrapped strips into one panorama of the wall.

The strips are already in the panorama's (s, θ) grid, so stitching is placement by each
frame's s (001, Fig. 8) and a weighted average (001, 4.1). Exposure compensation: the
gain of each strip against its predecessor from their overlap, chained, with the mean
log gain held at zero.

With `align` (BoreBench's addition) the placement is checked by the images themselves:
each strip is matched against its next neighbours where they overlap (normalised
cross-correlation, shifts in s and θ). Within a strip, s is metric — the wall is the
fitted surface of known size — but strips are placed by their camera's s, which carries
SfM's scale error. So the pairwise shifts grow with the strips' separation, d = b·Δs + c
(c: a small matching bias common to all pairs), and the robust slope b is the panorama's
scale error along s; `align` "scale" undoes it. `align` "pairs" instead solves one shift
per strip by least squares, weakly tied to its SfM placement.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from formats.files import read_json_object, write_json
from formats.grid import SThetaGrid
from formats.images import read_png, write_png
from formats.layout import RUN
from formats.threads import ordered_map

from .stage import Produced, StageConf

log = logging.getLogger(__name__)

NAME = "stitch"
INPUTS = {"strips": Produced("unwrap"), "unwrap": Produced("unwrap.json")}
OUTPUTS = (RUN.panorama, RUN.panorama_grid)


class Conf(StageConf):
    """extent "traversed": from the first camera to the last, as 001's panoramas span the
    inserted length; "seen": everything any strip reached, ahead of the last camera too.
    align: "scale", "pairs" or "none" (see the module doc); align_search_mm: the search;
    align_gaps: strip i is matched with i + gap (far gaps measure the scale, near ones see
    the same wall alike); align_prior: the weight tying each strip to its SfM placement
    ("pairs" only); align_window_mm: the scale error is measured locally over this length
    of pipe (0: one for the whole panorama); align_min_pairs: fewer matched pairs leave the
    SfM placement alone."""

    exposure_compensation: bool = True
    min_weight: float = Field(0.02, ge=0)
    extent: Literal["traversed", "seen"] = "traversed"
    align: Literal["scale", "pairs", "none"] = "scale"
    align_search_mm: float = Field(2.0, gt=0)
    align_gaps: tuple[int, ...] = (1, 2, 4, 8)
    align_window_mm: float = Field(60.0, ge=0)
    align_min_pairs: int = Field(100, ge=0)
    align_prior: float = Field(0.05, gt=0)


confs = {"weighted": Conf()}
confs["weighted-sfm-only"] = confs["weighted"].model_copy(update={"align": "none"})
confs["weighted-pairs"] = confs["weighted"].model_copy(update={"align": "pairs"})

SRGB_GAMMA = 2.2  # blending and exposure ratios work on (approximately) linear intensities
TO_LINEAR = ((np.arange(256, dtype=np.float32) / 255.0) ** SRGB_GAMMA).astype(np.float32)


class Blender:
    """Accumulates weighted strips on a (rows × width) grid.

    Pixel values are averaged as they are (sRGB), as 001 averages its images; exposure
    gains, measured on linear intensities, are applied through the sRGB curve.
    """

    def __init__(self, height: int, width: int) -> None:
        self.num = np.zeros((height, width, 3), np.float32)
        self.den = np.zeros((height, width), np.float32)

    def add(self, row0: int, rgba: np.ndarray, gain: float = 1.0) -> None:
        """Add an RGBA uint8 strip (weight in alpha) whose first row is `row0`."""
        rows = slice(row0, row0 + len(rgba))
        alpha = rgba[..., 3]
        self.num[rows] += (
            rgba[..., :3] * (alpha * np.float32(gain ** (1 / SRGB_GAMMA) / 255))[..., None]
        )
        self.den[rows] += alpha * np.float32(1 / 255)

    def result(self, min_weight: float) -> tuple[np.ndarray, np.ndarray]:
        """sRGB uint8 panorama and its coverage mask."""
        covered = self.den > min_weight
        rgb = self.num / np.maximum(self.den, 1e-12)[..., None]
        rgb[~covered] = 0.0
        return np.clip(np.round(rgb), 0, 255).astype(np.uint8), covered


def luminance(rgba: np.ndarray) -> np.ndarray:
    """Approximately linear luminance of a strip (the sRGB grey, linearised)."""
    import cv2

    return TO_LINEAR[cv2.cvtColor(np.ascontiguousarray(rgba[..., :3]), cv2.COLOR_RGB2GRAY)]


def pair_gain(a: tuple, b: tuple) -> float:
    """Gain that brings strip b to strip a's exposure, from the rows they share.

    Each strip is (row0, linear luminance, alpha); compared weighted by both alphas.
    """
    (ra, la, wa), (rb, lb, wb) = a, b
    lo, hi = max(ra, rb), min(ra + len(la), rb + len(lb))
    if hi <= lo:
        return 1.0
    la, lb = la[lo - ra : hi - ra], lb[lo - rb : hi - rb]
    w = wa[lo - ra : hi - ra] * (wb[lo - rb : hi - rb] / 255.0**2)
    ok = (w > 0.01) & (la < 0.98) & (lb < 0.98)  # saturated pixels say nothing of the gain
    if ok.sum() < 100:
        return 1.0
    return float(np.clip((w[ok] * la[ok]).sum() / max((w[ok] * lb[ok]).sum(), 1e-12), 0.25, 4))


def _smooth(x: np.ndarray, sigma: float, factor: int = 4) -> np.ndarray:
    """Gaussian blur of a smooth quantity, computed at 1/factor resolution (the local
    statistics need no more; four times cheaper per axis)."""
    import cv2

    h, w = x.shape
    small = cv2.resize(x, (max(1, w // factor), max(1, h // factor)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma / factor)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def normalised_strip(lum: np.ndarray, alpha: np.ndarray, sigma: float) -> np.ndarray:
    """Local-contrast-normalised luminance of a strip (Gaussian window `sigma` pixels),
    zero where it has little weight."""
    w = (alpha > 64).astype(np.float32)
    norm = np.maximum(_smooth(w, sigma), 1e-3)
    mean = _smooth(lum * w, sigma) / norm
    var = _smooth((lum - mean) ** 2 * w, sigma) / norm
    return ((lum - mean) / np.sqrt(var + 1e-6) * w).astype(np.float32)


def pair_offset(
    a: tuple[int, np.ndarray], b: tuple[int, np.ndarray], search: int, max_rows: int = 256
) -> tuple[float, float, float] | None:
    """Shift (rows, columns) that moves strip b onto strip a from where their rows put
    it, and the match score.

    Strips are (first row, normalised image); columns wrap around the pipe. At most
    `max_rows` rows from the middle of the overlap are matched, at full resolution (at
    half resolution the sub-pixel peak locks onto whole pixels and underestimates the
    small shifts the scale error makes). Sub-pixel peak.
    """
    import cv2

    (ra, na), (rb, nb) = a, b
    lo, hi = max(ra, rb) + search, min(ra + len(na), rb + len(nb)) - search
    if hi - lo < 2 * search:
        return None
    mid = (lo + hi) // 2
    lo, hi = max(lo, mid - max_rows // 2), min(hi, mid + max_rows // 2)
    tmpl = nb[lo - rb : hi - rb]
    band = na[lo - ra - search : hi - ra + search]
    region = np.concatenate([band[:, -search:], band, band[:, :search]], axis=1)
    mask = (np.abs(tmpl) > 0).astype(np.float32)
    if mask.mean() < 0.05:
        return None
    score = np.nan_to_num(cv2.matchTemplate(region, tmpl, cv2.TM_CCORR_NORMED, mask=mask))
    r, c = np.unravel_index(int(np.argmax(score)), score.shape)
    if not (0 < r < score.shape[0] - 1 and 0 < c < score.shape[1] - 1):
        return None  # at the edge of the search: no trustworthy peak

    def vertex(m, z, p):
        den = m - 2 * z + p
        return 0.0 if abs(den) < 1e-12 else 0.5 * (m - p) / den

    dr = r + vertex(score[r - 1, c], score[r, c], score[r + 1, c]) - search
    dc = c + vertex(score[r, c - 1], score[r, c], score[r, c + 1]) - search
    return float(dr), float(dc), float(score[r, c])


def fit_drift(sep: np.ndarray, d: np.ndarray, w: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Robust weighted line d = b·sep + c through pairwise shifts: (b, c, inliers).

    Rounds of rejection beyond 3.5 median absolute deviations of the residual.
    """
    keep = np.ones(len(d), bool)
    coef = np.zeros(2)
    for _ in range(3):
        a = np.c_[sep, np.ones_like(sep)][keep] * w[keep, None]
        coef, *_ = np.linalg.lstsq(a, d[keep] * w[keep], rcond=None)
        res = d - (coef[0] * sep + coef[1])
        mad = np.median(np.abs(res[keep] - np.median(res[keep]))) + 1e-9
        keep = np.abs(res) < 3.5 * 1.4826 * mad
        if keep.sum() < 3:
            break
    return float(coef[0]), float(coef[1]), keep


def drift_profile(
    mid: np.ndarray, sep: np.ndarray, d: np.ndarray, w: np.ndarray, at: np.ndarray, window: float
) -> np.ndarray:
    """Local slope b(row) of pairwise shifts against separation (bias already removed),
    from the pairs whose midpoint row lies within `window` rows; NaN where none."""
    out = np.full(len(at), np.nan)
    for k, row in enumerate(at):
        m = np.abs(mid - row) < window
        if m.sum() >= 10:
            out[k] = (w[m] * sep[m] * d[m]).sum() / max((w[m] * sep[m] ** 2).sum(), 1e-12)
    return out


def integrate_drift(rows: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """Row shift at each (sorted) strip row: the integral of the local scale error."""
    slope = np.interp(rows, rows[~np.isnan(slope)], slope[~np.isnan(slope)])
    shift = np.concatenate([[0.0], np.cumsum(0.5 * (slope[1:] + slope[:-1]) * np.diff(rows))])
    return shift - np.median(shift)


def solve_offsets(pairs: list[tuple[int, int, float, float, float]], n: int, prior: float):
    """Per-strip (row, column) shifts from pairwise ones: least squares on
    δ_j − δ_i = d_ij (weighted by the match score), plus prior · δ_i = 0."""
    out = np.zeros((n, 2))
    if not pairs:
        return out
    a = np.zeros((len(pairs) + n, n))
    rhs = np.zeros((len(pairs) + n, 2))
    for k, (i, j, dr, dc, score) in enumerate(pairs):
        w = max(score, 0.0)
        a[k, i], a[k, j] = -w, w
        rhs[k] = w * dr, w * dc
    a[len(pairs) :] = prior * np.eye(n)
    out, *_ = np.linalg.lstsq(a, rhs, rcond=None)
    return out


def chain_gains(pair_gains: list[float]) -> np.ndarray:
    """Gains of strips 0..n from the gains between neighbours.

    A strip's overlap with the one before lies closer to its own camera, so the LEDs
    light it more: neighbour ratios carry a steady bias that is lighting, not exposure.
    Its cumulative sum is a linear trend in log gain, which is removed; what remains is
    the frame-to-frame exposure change.
    """
    log_g = np.concatenate([[0.0], np.cumsum(np.log(pair_gains))])
    k = np.arange(len(log_g), dtype=np.float64)
    if len(log_g) > 2:
        log_g = log_g - np.polyval(np.polyfit(k, log_g, 1), k)
    return np.exp(log_g - log_g.mean())


def scan_strips(
    strips: Iterable[tuple[int, np.ndarray, np.ndarray]],
    px_per_m: float,
    conf: Conf,
    align: bool,
) -> tuple[list[float], np.ndarray, np.ndarray]:
    """One pass over the strips, given as (row0, luminance, alpha), holding only the last
    few: the exposure gains between neighbours, the neighbour matches (rows i, j, row
    separation, d_row, d_col, score) when `align`, and each strip's row0."""
    sigma = 2e-3 * px_per_m
    search = max(3, int(round(conf.align_search_mm * 1e-3 * px_per_m)))
    gaps = conf.align_gaps if align else []
    recent: deque = deque(maxlen=max(gaps, default=0) + 1)  # (index, row0, lum, alpha, norm)
    gains, pairs, rows = [], [], []
    for i, (row0, lum, alpha) in enumerate(strips):
        norm = normalised_strip(lum, alpha, sigma) if align else None
        if recent:
            gains.append(pair_gain(recent[-1][1:4], (row0, lum, alpha)))
        for j, row_j, _, _, norm_j in recent:
            if i - j in gaps:
                found = pair_offset((row_j, norm_j), (row0, norm), search)
                if found is not None and found[2] > 0.3:
                    pairs.append((j, i, row0 - row_j, *found))
        recent.append((i, row0, lum, alpha, norm))
        rows.append(row0)
    if align:
        log.info("stitch: %d strip pairs matched for alignment", len(pairs))
    return gains, np.array(pairs, float).reshape(-1, 6), np.array(rows, float)


def align_strips(loaded: list, px_per_m: float, conf: Conf) -> tuple[np.ndarray, dict]:
    """Shifts (rows, columns) of each strip, given as (row0, luminance, alpha), that make
    neighbouring strips agree."""
    _, pairs, rows = scan_strips(loaded, px_per_m, conf, align=True)
    return offsets_from_pairs(pairs, rows, px_per_m, conf)


def offsets_from_pairs(
    pairs: np.ndarray, rows: np.ndarray, px_per_m: float, conf: Conf
) -> tuple[np.ndarray, dict]:
    """Each strip's (rows, columns) shift from the neighbour matches (see module doc)."""
    n = len(rows)
    if conf.align == "pairs":
        found = [(int(i), int(j), dr, dc, sc) for i, j, _, dr, dc, sc in pairs]
        return solve_offsets(found, n, conf.align_prior), {"pairs": len(pairs)}
    if len(pairs) < conf.align_min_pairs:
        # Too few to tell a scale error from matching noise (the tiny preset's 14 pairs
        # "found" +1.6 %).
        log.info("stitch: only %d strip pairs matched, placement left to SfM", len(pairs))
        return np.zeros((n, 2)), {"pairs": len(pairs)}
    sep, w = pairs[:, 2], np.maximum(pairs[:, 5], 0.0)
    b_row, c_row, keep = fit_drift(sep, pairs[:, 3], w)
    info = {"pairs": len(pairs), "s_scale_correction": b_row, "pair_bias_px": c_row}
    if conf.align_window_mm:
        # The scale error varies along the pipe (local scale from noisy section fits).
        mid = rows[pairs[:, 0].astype(int)] + 0.5 * sep
        window = conf.align_window_mm * 1e-3 * px_per_m
        k = keep & (sep > 0)
        slope = drift_profile(mid[k], sep[k], pairs[k, 3] - c_row, w[k], rows, window)
        if np.isfinite(slope).any():
            info["local_s_scale_correction"] = np.nan_to_num(slope).tolist()
            return np.c_[integrate_drift(rows, slope), np.zeros(n)], info
    log.info("stitch: s scale corrected by %+.3f %% (pair bias %.2f px)", 100 * b_row, c_row)
    return np.c_[b_row * (rows - np.median(rows)), np.zeros(n)], info


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    pano_path = out_dir / RUN.panorama
    strips_dir = inputs["strips"]
    info = read_json_object(inputs["unwrap"], "unwrap.json written by the unwrap stage")
    strips = info["strips"]
    height = int(np.ceil(info["length_m"] * info["px_per_m"]))
    blender = Blender(height, info["width_px"])

    def read(rec: dict) -> np.ndarray:
        return read_png(strips_dir / rec["name"])

    # Two passes over the files, so that memory holds a few strips, not all of them
    # (6.8 GB for the 1.83 m box-oil preset when it held all): gains and matches, then
    # blending with them.
    align = conf.align != "none" and len(strips) > 1

    def read_luminance(rec: dict) -> tuple:
        rgba = read(rec)
        return rec["row0"], luminance(rgba), rgba[..., 3]

    # Strips are decoded a few ahead on every core (PNG decoding releases the GIL).
    lums = ordered_map(read_luminance, strips)
    pair_gains, pairs, rows = scan_strips(lums, info["px_per_m"], conf, align)
    gains = np.ones(len(strips))
    if conf.exposure_compensation and len(strips) > 1:
        gains = chain_gains(pair_gains)
    offsets, alignment = np.zeros((len(strips), 2)), {}
    if align:
        offsets, alignment = offsets_from_pairs(pairs, rows, info["px_per_m"], conf)
    loaded = zip((rec["row0"] for rec in strips), ordered_map(read, strips), strict=True)
    for (row0, rgba), g, (dr, dc) in zip(loaded, gains, offsets, strict=True):
        row0 = int(round(row0 + dr))
        if row0 < 0 or row0 + len(rgba) > height:
            rgba = rgba[max(0, -row0) : height - row0]
            row0 = max(row0, 0)
        blender.add(row0, np.roll(rgba, int(round(dc)), axis=1), float(g))
    pano, covered = blender.result(conf.min_weight)
    if conf.extent == "traversed" and strips:
        # Camera rows, moved with their strips by the alignment.
        cam_rows = np.array([rec["s_camera_m"] for rec in strips]) * info["px_per_m"]
        cam_rows += offsets[:, 0]
        lo, hi = int(round(cam_rows.min())), int(round(cam_rows.max()))
        covered[:lo] = False
        covered[hi:] = False
    rows = np.flatnonzero(covered.any(axis=1))
    r0, r1 = (int(rows[0]), int(rows[-1]) + 1) if len(rows) else (0, 0)
    rgba = np.dstack([pano[r0:r1], (covered[r0:r1] * 255).astype(np.uint8)])
    write_png(pano_path, rgba)
    px = info["px_per_m"]
    grid = SThetaGrid(px, r0 / px, info["perimeter_m"], info["width_px"], r1 - r0, info["section"])
    write_json(
        out_dir / RUN.panorama_grid,
        grid.to_json(
            coverage="alpha channel: 255 where any frame contributed",
            origin="s from the start of the fitted pipe; θ = 0 toward the first frame's image top",
            exposure_gains=gains.tolist(),
            alignment={"mode": conf.align, **alignment},
            alignment_offsets_px=offsets.tolist(),
        ),
    )
    log.info("stitch: %d strips into %d x %d px", len(strips), info["width_px"], r1 - r0)
    return pano_path
