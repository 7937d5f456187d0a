"""Image formation after the renderer: vignetting, auto-exposure, sensor noise, sRGB, 8 bit.

Pure NumPy. The renderer gives scene radiance L (W m⁻² sr⁻¹ per RGB channel). At base
sensitivity `gain` the sensor's wells fill (signal 1) when L · shutter · gain = 1, so the
electrons collected are L · shutter · gain · full_well. Auto-exposure multiplies that by
a factor A: below 1 it acts as a shorter effective exposure (fewer electrons), above 1 as
analogue gain (amplifying shot and read noise alike) — so the dark side of an
un-centralised videoscope is noisy, as in the seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera_models import CameraModel

LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


def field_radius(cam: CameraModel) -> np.ndarray:
    """Distance of each pixel from the optical centre, 0 there and 1 at the image edge.

    The edge is the image circle for fisheyes, the half diagonal for pinholes; a 360°
    camera is two back-to-back fisheyes, so its "edge" is the stitch line at ±90°.
    """
    v, u = np.meshgrid(np.arange(cam.height) + 0.5, np.arange(cam.width) + 0.5, indexing="ij")
    if cam.model == "EQUIRECTANGULAR":
        lon = (u / cam.width - 0.5) * 2 * math.pi
        lat = (v / cam.height - 0.5) * math.pi
        # Angle from the nearer lens axis (front +z or back -z).
        cos_axis = np.abs(np.cos(lat) * np.cos(lon))
        return np.arccos(np.clip(cos_axis, 0, 1)) / (math.pi / 2)
    cx, cy = cam.params[2], cam.params[3]
    r = np.hypot(u - cx, v - cy)
    if cam.model == "OPENCV_FISHEYE" and cam.max_theta < math.pi:
        edge = cam.params[0] * cam.max_theta
    else:
        edge = math.hypot(cam.width / 2, cam.height / 2)
    return np.clip(r / edge, 0, 1)


def vignetting_map(cam: CameraModel, strength: float) -> np.ndarray:
    """Relative illumination (H, W): 1 at the centre, 1 - strength at the image edge."""
    return (1.0 - strength * field_radius(cam) ** 2).astype(np.float32)


def metering_weights(cam: CameraModel) -> np.ndarray:
    """Centre-weighted metering, as videoscopes do; a 360° camera meters evenly."""
    if cam.model == "EQUIRECTANGULAR":
        return np.ones((cam.height, cam.width), np.float32)
    return (1.0 - 0.9 * field_radius(cam) ** 2).astype(np.float32)


@dataclass
class AutoExposure:
    """Exposure control that moves toward the target mean signal with a time constant."""

    target: float
    time_constant: float
    factor: float | None = None  # None until the first frame meters the scene

    def update(self, signal_at_unit: np.ndarray, weights: np.ndarray, dt: float) -> float:
        """Meter a frame (signal at factor 1) and return the factor to expose it with."""
        wanted = metered_factor(signal_at_unit, weights, self.target)
        if self.factor is None:
            self.factor = wanted
        else:
            alpha = 1.0 - math.exp(-dt / self.time_constant)
            self.factor = math.exp((1 - alpha) * math.log(self.factor) + alpha * math.log(wanted))
        return self.factor


# A camera meters on a reduced statistics image, not on every photosite: frames larger
# than this many pixels are metered on every s-th pixel of every s-th row. Sorting the
# 7.4 million luminances of a 3840 × 1920 frame cost 0.8 s; on a brick-well frame the
# factor of every 4th pixel (2nd at 1920 × 960) is 0.35 % (0.27 %) from all pixels', a
# third of an 8-bit level, and the exposure loop smooths it over frames.
METERING_PIXELS = 1 << 19


def metering_stride(height: int, width: int) -> int:
    """The step between metered pixels (both ways) of a height × width frame."""
    return max(1, math.ceil(math.sqrt(height * width / METERING_PIXELS)))


def metered_factor(
    signal: np.ndarray, weights: np.ndarray, target: float, stride: int | None = None
) -> float:
    """Factor A whose weighted mean of min(A · luminance, 1) is the target.

    `weights` (H, W) is the metering pattern; zero outside the image. Large frames are
    metered on a regular subset of pixels (`stride`, default `metering_stride`). The
    clipped mean is piecewise linear in A, with a knee where each pixel clips (A =
    1 / luminance), so it is solved exactly on the luminances sorted once: 60 bisection
    steps over every pixel cost half a second a frame at 1920 × 960.
    """
    stride = metering_stride(*weights.shape) if stride is None else stride
    signal, weights = signal[::stride, ::stride], weights[::stride, ::stride]
    keep = weights > 0
    luma = (signal[keep] @ LUMA).astype(np.float64)
    w = weights[keep].astype(np.float64)
    if luma.size == 0 or luma.max() <= 0:
        return 1.0
    order = np.argsort(luma)[::-1]  # brightest first: they clip first as A grows
    luma, w = luma[order], w[order] / w.sum()
    clipped = np.concatenate([[0.0], np.cumsum(w)])  # W_m: weight of the m brightest
    rest = np.cumsum((w * luma)[::-1])[::-1]  # S_m: weighted luminance from m on
    rest = np.concatenate([rest, [0.0]])
    with np.errstate(divide="ignore", invalid="ignore"):
        # Clipped mean at each knee A = 1 / luma[m]: the m + 1 brightest are clipped.
        at_knee = np.where(luma > 0, clipped[1:] + rest[1:] / luma, np.inf)
    m = int(np.searchsorted(at_knee, target))  # the m brightest clip at the answer
    lo, hi = 1e-6 / luma[0], 1e6 / max(float(luma.mean()), 1e-30)
    if m >= len(luma) or rest[m] <= 0:  # the target is out of reach: as bright as allowed
        return float(hi)
    return float(min(max((target - clipped[m]) / rest[m], lo), hi))


def highlight_factor(signal: np.ndarray, valid: np.ndarray, level: float = 0.85) -> float:
    """Factor A that puts the brightest 0.5 % of the image at `level`: exposure locked on
    the highlights, as one sets a camera for a calibration board (no clipped whites)."""
    luma = signal[valid] @ LUMA
    top = float(np.percentile(luma, 99.5)) if luma.size else 0.0
    return level / top if top > 0 else 1.0


def expose(
    signal_at_unit: np.ndarray,
    *,
    factor: float,
    noise: bool,
    full_well: float,
    read_noise: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Linear signal in [0, 1] from the signal at factor 1 (L · shutter · gain · vignetting)."""
    electrons = signal_at_unit * np.float32(full_well * min(factor, 1.0))
    if noise:
        electrons = shot_noise(electrons, rng)
        electrons += rng.standard_normal(electrons.shape, np.float32) * np.float32(read_noise)
    return np.clip(electrons * (max(factor, 1.0) / full_well), 0.0, 1.0).astype(np.float32)


# Above this mean count Poisson noise is drawn as its normal approximation, rounded: the
# skew left out, 1/sqrt(λ) ≤ 0.1, is far below one 8-bit level, and numpy's Poisson
# sampler cost 2.0 s of a 3840 × 1920 frame (this, 0.6 s).
POISSON_EXACT_BELOW = 100.0


def shot_noise(electrons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Photon counts (float32) with mean `electrons`: Poisson where the mean is below
    `POISSON_EXACT_BELOW`, its rounded normal approximation above."""
    lam = np.maximum(electrons, 0.0, dtype=np.float32)
    out = rng.standard_normal(lam.shape, np.float32)
    out *= np.sqrt(lam)
    out += lam
    np.rint(out, out=out)
    np.maximum(out, 0.0, out=out)
    dark = np.flatnonzero(lam < POISSON_EXACT_BELOW)
    out.flat[dark] = rng.poisson(lam.flat[dark])
    return out


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear [0, 1] → sRGB-encoded [0, 1]."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    x = np.clip(encoded, 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))


# 8-bit coding by table: code c + 1 starts where the encoded value reaches c + 1/2, at the
# linear value _CODE_STEPS[c]. The curve rises at most 3295 codes per unit (its linear
# toe), so a bin of 1/4096 holds at most one step: the bin's first code, plus one past its
# step. Four times as fast as the power law on a frame, and the same codes (a code
# differs only where float32 rounding of the curve put a value on the other side).
_CODE_BINS = 4096
_CODE_STEPS = srgb_decode((np.arange(255) + 0.5) / 255)
_BIN_CODE = np.searchsorted(_CODE_STEPS, np.arange(_CODE_BINS) / _CODE_BINS, "right").astype(
    np.uint8
)
_CODE_STEPS = np.append(_CODE_STEPS, np.inf).astype(np.float32)


def to_uint8(linear: np.ndarray) -> np.ndarray:
    """8-bit sRGB codes of linear values (clipped to [0, 1]), rounded to the nearest code."""
    x = np.clip(np.asarray(linear, np.float32), 0.0, 1.0)
    bins = (x * np.float32(_CODE_BINS)).astype(np.int32)
    np.minimum(bins, _CODE_BINS - 1, out=bins)
    code = _BIN_CODE[bins]
    code += x >= _CODE_STEPS[code]
    return code
