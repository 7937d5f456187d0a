"""Stage: weighted stitching of the unwrapped strips into one panorama of the wall.

The strips the unwrap stage planned are made here from their frames (strips.py) as they
are needed, on every core, twice (once to measure, once to blend), which costs less than
writing and reading them as images. They are already in the panorama's (s, θ) grid, so
stitching is placement by each frame's s (001, Fig. 8) and a weighted average (001, 4.1).
Exposure compensation: the gain of each strip against its predecessor from their
overlap, chained, with the mean log gain held at zero.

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
import threading
from collections import deque
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from formats.files import read_json_object, write_json
from formats.grid import SThetaGrid
from formats.images import write_png
from formats.layout import RUN
from formats.threads import ordered_map, pool_size

from .stage import Produced, StageConf
from .strip_source import strip_source

log = logging.getLogger(__name__)

NAME = "stitch"
INPUTS = {
    "unwrap": Produced("unwrap.json"),
    "images": Produced(f"{RUN.sfm}/images"),
    "mask": Produced(RUN.frames_mask, optional=True),
    "sparse": Produced(RUN.sparse),
    "fit": Produced(RUN.fit),
}
OUTPUTS = (RUN.panorama, RUN.panorama_grid)


class Conf(StageConf):
    """extent "traversed": from the first camera to the last, as 001's panoramas span the
    inserted length; "seen": everything any strip reached, ahead of the last camera too.
    align: "scale", "pairs" or "none" (see the module doc); align_search_mm: the search;
    align_gaps: strip i is matched with i + gap (far gaps measure the scale, near ones see
    the same wall alike); align_prior: the weight tying each strip to its SfM placement
    ("pairs" only); align_window_mm: the scale error is measured locally over this length
    of pipe (0: one for the whole panorama); align_rows: at most this many rows of each
    overlap are matched; align_min_pairs: fewer matched pairs leave the
    SfM placement alone. cache_mb: strips made to measure are kept for blending up to
    this much memory; the rest are made again (0: all)."""

    exposure_compensation: bool = True
    min_weight: float = Field(0.02, ge=0)
    extent: Literal["traversed", "seen"] = "traversed"
    align: Literal["scale", "pairs", "none"] = "scale"
    align_search_mm: float = Field(2.0, gt=0)
    align_gaps: tuple[int, ...] = (1, 2, 4, 8)
    align_window_mm: float = Field(60.0, ge=0)
    align_min_pairs: int = Field(100, ge=0)
    align_prior: float = Field(0.05, gt=0)
    align_rows: int = Field(128, ge=16)
    align_col_step: int = Field(2, ge=1)
    cache_mb: float = Field(1024.0, ge=0)


confs = {"weighted": Conf()}
confs["weighted-sfm-only"] = confs["weighted"].model_copy(update={"align": "none"})
confs["weighted-pairs"] = confs["weighted"].model_copy(update={"align": "pairs"})

SRGB_GAMMA = 2.2  # blending and exposure ratios work on (approximately) linear intensities
TO_LINEAR = ((np.arange(256, dtype=np.float32) / 255.0) ** SRGB_GAMMA).astype(np.float32)
# Exposure gains are ratios of sums over the overlap: every 4th row and column tells
# them as well as all (tested), at 1/16 of the cost.
GAIN_STEP = 4
NORMALISE_SIGMA_M = 2e-3  # the local-contrast window of the strips matched for `align`


class Blender:
    """Accumulates weighted strips on a (rows × width) grid.

    Pixel values are averaged as they are (sRGB), as 001 averages its images; exposure
    gains, measured on linear intensities, are applied through the sRGB curve.
    """

    def __init__(self, height: int, width: int) -> None:
        self.num = np.zeros((height, width, 3), np.float32)
        self.den = np.zeros((height, width), np.float32)  # sums of alpha (0..255 each)

    @staticmethod
    def weigh(rgba: np.ndarray, gain: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
        """An RGBA uint8 strip ready to add: colour × weight (uint16), weight and the
        scale that makes them the average's terms. A worker thread computes them; the
        blender only sums (OpenCV: six times NumPy's broadcasting here)."""
        import cv2

        alpha = cv2.extractChannel(rgba, 3)
        rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)
        num = cv2.multiply(rgb, cv2.merge([alpha] * 3), dtype=cv2.CV_16U)
        return num, alpha, gain ** (1 / SRGB_GAMMA) / 255

    def add_weighted(self, row0: int, weighed: tuple[np.ndarray, np.ndarray, float]) -> None:
        """Add a weighed strip whose first row is `row0`."""
        import cv2

        num, alpha, scale = weighed
        rows = slice(row0, row0 + len(alpha))
        into = self.num[rows]  # a view: OpenCV sums into it in place
        cv2.addWeighted(num, scale, into, 1.0, 0.0, dst=into, dtype=cv2.CV_32F)
        cv2.accumulate(alpha, self.den[rows])

    def add(self, row0: int, rgba: np.ndarray, gain: float = 1.0) -> None:
        """Add an RGBA uint8 strip (weight in alpha) whose first row is `row0`."""
        self.add_weighted(row0, self.weigh(rgba, gain))

    def result(self, min_weight: float) -> tuple[np.ndarray, np.ndarray]:
        """sRGB uint8 panorama and its coverage mask."""
        den = self.den * np.float32(1 / 255)  # the sums of alpha, as weights 0..1
        covered = den > min_weight
        rgb = self.num / np.maximum(den, 1e-12)[..., None]
        rgb[~covered] = 0.0
        return np.clip(np.round(rgb), 0, 255).astype(np.uint8), covered


def luminance(rgba: np.ndarray) -> np.ndarray:
    """Approximately linear luminance of a strip (the sRGB grey, linearised)."""
    import cv2

    code = cv2.COLOR_RGBA2GRAY if rgba.shape[-1] == 4 else cv2.COLOR_RGB2GRAY
    return cv2.LUT(cv2.cvtColor(np.ascontiguousarray(rgba), code), TO_LINEAR)


class StripCache:
    """Strips made in the measuring pass, kept for the blending pass within a memory
    budget (thread-safe: workers offer, the blending pass takes)."""

    def __init__(self, budget_bytes: float) -> None:
        self.budget, self.used = budget_bytes, 0
        self.strips: dict[str, np.ndarray] = {}
        self.lock = threading.Lock()

    def offer(self, name: str, rgba: np.ndarray) -> None:
        with self.lock:
            if self.used + rgba.nbytes <= self.budget:
                self.strips[name] = rgba
                self.used += rgba.nbytes

    def take(self, name: str) -> np.ndarray | None:
        with self.lock:
            rgba = self.strips.pop(name, None)
            self.used -= 0 if rgba is None else rgba.nbytes
            return rgba


def gain_sample(row0: int, rgba: np.ndarray, step: int = GAIN_STEP) -> tuple:
    """A strip's (row0, linear luminance, alpha) on every `step`-th row and column of the
    panorama's grid, in units of `step` rows: the samples of two strips coincide."""
    k0 = (-row0) % step
    sub = rgba[k0::step, ::step]
    return (row0 + k0) // step, luminance(sub), np.ascontiguousarray(sub[..., 3])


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


def _blurred_small(x: np.ndarray, sigma: float, factor: int) -> np.ndarray:
    """Gaussian blur of a smooth quantity at 1/factor resolution (local statistics need
    no more; `factor`² times cheaper)."""
    import cv2

    h, w = (max(1, n // factor) for n in x.shape)
    # A whole factor: OpenCV's fast path (the last few rows and columns are left out).
    small = cv2.resize(x[: h * factor, : w * factor], (w, h), interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(small, (0, 0), sigma / factor)


def normalised_strip(
    lum: np.ndarray, alpha: np.ndarray, sigma: float, factor: int = 4
) -> np.ndarray:
    """Local-contrast-normalised luminance of a strip (Gaussian window `sigma` pixels),
    zero where it has little weight. The local mean and deviation are computed at
    1/factor resolution and brought back to every pixel."""
    import cv2

    w = (alpha > 64).astype(np.float32)
    lw = lum * w
    norm = np.maximum(_blurred_small(w, sigma, factor), 1e-3)
    mean = _blurred_small(lw, sigma, factor) / norm
    var = np.maximum(_blurred_small(lw * lum, sigma, factor) / norm - mean**2, 0.0)
    size = (lum.shape[1], lum.shape[0])
    mean = cv2.resize(mean, size, interpolation=cv2.INTER_LINEAR)
    inv_dev = cv2.resize(1.0 / np.sqrt(var + 1e-6), size, interpolation=cv2.INTER_LINEAR)
    return ((lum - mean) * inv_dev * w).astype(np.float32, copy=False)


def pair_offset(
    a: tuple[int, np.ndarray],
    b: tuple[int, np.ndarray],
    search: int,
    max_rows: int = 256,
    col_search: int | None = None,
) -> tuple[float, float, float] | None:
    """Shift (rows, columns) that moves strip b onto strip a from where their rows put
    it, and the match score.

    Strips are (first row, normalised image); columns wrap around the pipe. At most
    `max_rows` rows from the middle of the overlap are matched, at full resolution (at
    half resolution the sub-pixel peak locks onto whole pixels and underestimates the
    small shifts the scale error makes). Sub-pixel peak. `search` rows and `col_search`
    columns (default: `search`) each way.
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
    cs = search if col_search is None else col_search
    region = np.concatenate([band[:, -cs:], band, band[:, :cs]], axis=1)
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
    dc = c + vertex(score[r, c - 1], score[r, c], score[r, c + 1]) - cs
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


def strip_features(
    row0: int, rgba: np.ndarray, sigma: float, align: bool, col_step: int = 1
) -> tuple:
    """What the measuring pass needs of a strip: (row0, its gain sample, its normalised
    luminance when `align`, else None), the latter averaged over `col_step` columns."""
    if not align:
        return row0, gain_sample(row0, rgba), None
    import cv2

    lum, alpha = luminance(rgba), cv2.extractChannel(rgba, 3)
    if col_step > 1:
        size = (lum.shape[1] // col_step, lum.shape[0])
        cols = size[0] * col_step
        lum = cv2.resize(lum[:, :cols], size, interpolation=cv2.INTER_AREA)
        alpha = cv2.resize(alpha[:, :cols], size, interpolation=cv2.INTER_AREA)
    return row0, gain_sample(row0, rgba), normalised_strip(lum, alpha, sigma)


def scan_strips(
    strips: Iterable[tuple[int, tuple, np.ndarray | None]],
    px_per_m: float,
    conf: Conf,
    align: bool,
) -> tuple[list[float], np.ndarray, np.ndarray]:
    """One pass over the strips, given as `strip_features`, holding only the last few:
    the exposure gains between neighbours, the neighbour matches (rows i, j, row
    separation, d_row, d_col, score) when `align`, and each strip's row0. The matches
    run on a pool of threads beside the strips' own (OpenCV releases the GIL)."""
    search = max(3, int(round(conf.align_search_mm * 1e-3 * px_per_m)))
    gaps = conf.align_gaps if align else []
    recent: deque = deque(maxlen=max(gaps, default=0) + 1)  # (index, row0, sample, norm)
    gains, jobs, rows = [], [], []
    workers = pool_size()
    with ThreadPoolExecutor(workers) as pool:
        for i, (row0, sample, norm) in enumerate(strips):
            if recent:
                gains.append(pair_gain(recent[-1][2], sample))
            for j, row_j, _, norm_j in recent:
                if i - j in gaps:
                    found = pool.submit(
                        pair_offset,
                        (row_j, norm_j),
                        (row0, norm),
                        search,
                        conf.align_rows,
                        max(3, search // conf.align_col_step),
                    )
                    jobs.append((j, i, row0 - row_j, found))
            recent.append((i, row0, sample, norm))
            rows.append(row0)
            if len(jobs) > 4 * workers:  # hold the strips waiting for a match to a few
                jobs[-4 * workers][3].result()
    step = conf.align_col_step
    pairs = [(j, i, sep, *f.result()) for j, i, sep, f in jobs if f.result() is not None]
    pairs = [(j, i, sep, dr, dc * step, sc) for j, i, sep, dr, dc, sc in pairs if sc > 0.3]
    if align:
        log.info("stitch: %d strip pairs matched for alignment", len(pairs))
    return gains, np.array(pairs, float).reshape(-1, 6), np.array(rows, float)


def align_strips(loaded: list, px_per_m: float, conf: Conf) -> tuple[np.ndarray, dict]:
    """Shifts (rows, columns) of each strip, given as (row0, RGBA), that make
    neighbouring strips agree."""
    sigma = NORMALISE_SIGMA_M * px_per_m
    step = conf.align_col_step
    feats = (strip_features(row0, rgba, sigma, True, step) for row0, rgba in loaded)
    _, pairs, rows = scan_strips(feats, px_per_m, conf, align=True)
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


def placed(row0: int, rgba: np.ndarray, height: int) -> tuple[int, np.ndarray]:
    """A strip's first row and rows, cut to the panorama's [0, height)."""
    if row0 < 0 or row0 + len(rgba) > height:
        rgba = rgba[max(0, -row0) : height - row0]
        row0 = max(row0, 0)
    return row0, rgba


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    pano_path = out_dir / RUN.panorama
    info = read_json_object(inputs["unwrap"], "unwrap.json written by the unwrap stage")
    strips = info["strips"]
    height = int(np.ceil(info["length_m"] * info["px_per_m"]))
    blender = Blender(height, info["width_px"])
    make = strip_source(info, inputs, inputs["unwrap"])
    # Two passes over the frames, so that memory holds a few strips, not all of them
    # (6.8 GB for the 1.83 m box-oil preset when it held all): gains and matches, then
    # blending with them. Strips are made a few ahead on every core.
    align = conf.align != "none" and len(strips) > 1
    sigma = NORMALISE_SIGMA_M * info["px_per_m"]
    cache = StripCache(conf.cache_mb * 2**20)

    def measured(r: dict) -> tuple:
        rgba = make(r)
        cache.offer(r["name"], rgba)
        return strip_features(r["row0"], rgba, sigma, align, conf.align_col_step)

    feats = ordered_map(measured, strips)
    pair_gains, pairs, rows = scan_strips(feats, info["px_per_m"], conf, align)
    gains = np.ones(len(strips))
    if conf.exposure_compensation and len(strips) > 1:
        gains = chain_gains(pair_gains)
    offsets, alignment = np.zeros((len(strips), 2)), {}
    if align:
        offsets, alignment = offsets_from_pairs(pairs, rows, info["px_per_m"], conf)

    def weighed(job: tuple) -> tuple[int, tuple]:
        r, g, (dr, dc) = job
        rgba = cache.take(r["name"])
        rgba = make(r) if rgba is None else rgba
        row0, rgba = placed(int(round(r["row0"] + dr)), rgba, height)
        if round(dc):  # "pairs" only: "scale" moves strips along s alone
            rgba = np.roll(rgba, int(round(dc)), axis=1)
        return row0, Blender.weigh(rgba, float(g))

    for row0, strip in ordered_map(weighed, zip(strips, gains, offsets, strict=True)):
        blender.add_weighted(row0, strip)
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
