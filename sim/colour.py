"""Colours and blends shared by the noise engine, the wall materials and painted features.

Colours are linear RGB in [0, 1]; maps being built are channel-first (3, h, w).
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def srgb_to_linear(c: Array | tuple[float, ...]) -> Array:
    """sRGB-encoded values in [0, 1] to linear."""
    c = np.asarray(c, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(c: Array) -> Array:
    """Linear values in [0, 1] to sRGB encoding."""
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055).astype(np.float32)


def rgb8(r: int, g: int, b: int) -> Array:
    """A linear colour from 8-bit sRGB, as one picks it from a photo."""
    return srgb_to_linear(np.array([r, g, b], dtype=np.float32) / 255.0)


def as_colour(c: Array | tuple[float, ...]) -> Array:
    """A colour (3,) as (3, 1, 1) to broadcast over channel-first maps; maps pass through."""
    c = np.asarray(c, np.float32)
    return c.reshape(3, 1, 1) if c.ndim == 1 else c


def mix(a: Array, b: Array | tuple[float, ...], t: Array | float) -> Array:
    """Blend channel-first colours (3, h, w) toward ``b`` ((3,) or (3, h, w)) by weights (h, w)."""
    return a + (as_colour(b) - a) * t


def smoothstep(e0: float | Array, e1: float | Array, x: Array) -> Array:
    """Hermite step from 0 at ``e0`` to 1 at ``e1`` (``e1 < e0`` steps down), float32."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return (t * t * (3.0 - 2.0 * t)).astype(np.float32)


def lerp(a: float, b: float, t: float) -> float:
    """``a`` at t = 0 to ``b`` at t = 1 (scalars, e.g. a parameter graded by richness)."""
    return a + (b - a) * t
