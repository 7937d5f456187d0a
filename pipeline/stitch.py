"""Stage: weighted stitching of the unwrapped strips into one panorama of the wall.

The strips are already in the panorama's (s, θ) grid, so stitching is placement by each
frame's s (001, Fig. 8) and a weighted average (001, 4.1). Exposure compensation: the
gain of each strip against its predecessor from their overlap, chained, with the mean
log gain held at zero.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from .fileio import read_image, read_json, write_image, write_json
from .stage import is_done, mark_done, stage_key

log = logging.getLogger(__name__)

NAME = "stitch"
confs: dict[str, dict[str, Any]] = {
    # extent "traversed": from the first camera to the last, as 001's panoramas span the
    # inserted length; "seen": everything any strip reached, ahead of the last camera too.
    "weighted": {"exposure_compensation": True, "min_weight": 0.02, "extent": "traversed"},
    "weighted-raw": {"exposure_compensation": False, "min_weight": 0.02, "extent": "traversed"},
}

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


def pair_gain(a: tuple[int, np.ndarray], b: tuple[int, np.ndarray]) -> float:
    """Gain that brings strip b to strip a's exposure, from the rows they share.

    Each strip is (row0, RGBA uint8). Compared on linear luminance, weighted by both.
    """
    (ra, sa), (rb, sb) = a, b
    lo, hi = max(ra, rb), min(ra + len(sa), rb + len(sb))
    if hi <= lo:
        return 1.0
    pa, pb = sa[lo - ra : hi - ra], sb[lo - rb : hi - rb]
    w = (pa[..., 3] / 255.0) * (pb[..., 3] / 255.0)
    la, lb = TO_LINEAR[pa[..., :3]].mean(-1), TO_LINEAR[pb[..., :3]].mean(-1)
    ok = (w > 0.01) & (la < 0.98) & (lb < 0.98)  # saturated pixels say nothing of the gain
    if ok.sum() < 100:
        return 1.0
    return float(np.clip((w[ok] * la[ok]).sum() / max((w[ok] * lb[ok]).sum(), 1e-12), 0.25, 4))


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


def main(conf: dict[str, Any], strips_dir: Path, out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    pano_path = out_dir / "panorama.png"
    unwrap_json = Path(strips_dir).parent / "unwrap.json"
    key = stage_key(NAME, conf, {"strips": strips_dir, "unwrap": unwrap_json})
    if is_done(out_dir, NAME, key):
        return pano_path
    info = read_json(unwrap_json, "unwrap.json written by the unwrap stage")
    strips = info["strips"]
    height = int(np.ceil(info["length_m"] * info["px_per_m"]))
    blender = Blender(height, info["width_px"])
    prev, pair = None, []
    loaded = []
    for rec in strips:
        rgba = read_image(Path(strips_dir) / rec["name"])
        loaded.append((rec["row0"], rgba))
        if conf["exposure_compensation"] and prev is not None:
            pair.append(pair_gain(prev, loaded[-1]))
        prev = loaded[-1]
    gains = chain_gains(pair) if conf["exposure_compensation"] else np.ones(len(loaded))
    for (row0, rgba), g in zip(loaded, gains, strict=True):
        blender.add(row0, rgba, float(g))
    pano, covered = blender.result(conf["min_weight"])
    if conf["extent"] == "traversed" and strips:
        s_cams = [rec["s_camera_m"] for rec in strips]
        lo, hi = (
            int(round(min(s_cams) * info["px_per_m"])),
            int(round(max(s_cams) * info["px_per_m"])),
        )
        covered[:lo] = False
        covered[hi:] = False
    rows = np.flatnonzero(covered.any(axis=1))
    r0, r1 = (int(rows[0]), int(rows[-1]) + 1) if len(rows) else (0, 0)
    rgba = np.dstack([pano[r0:r1], (covered[r0:r1] * 255).astype(np.uint8)])
    write_image(pano_path, rgba)
    px = info["px_per_m"]
    write_json(
        out_dir / "panorama.json",
        {
            "coords": "s-theta",
            "px_per_m": px,
            "s_start_m": r0 / px,
            "perimeter_m": info["perimeter_m"],
            "width_px": info["width_px"],
            "height_px": r1 - r0,
            "section": info["section"],
            "coverage": "alpha channel: 255 where any frame contributed",
            "origin": "s from the start of the fitted pipe; θ = 0 toward the first frame's "
            "image top",
            "exposure_gains": gains.tolist(),
        },
    )
    log.info("stitch: %d strips into %d x %d px", len(loaded), info["width_px"], r1 - r0)
    mark_done(out_dir, NAME, key)
    return pano_path
