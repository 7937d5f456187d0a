"""Independent random streams derived from a scene's one seed.

Each use of randomness (texture, motion, sensor noise of frame k, calibration error, …)
draws from its own stream, so that changing one part of a scene leaves the others as
they were, and the same spec and seed give the same dataset.
"""

from __future__ import annotations

import zlib

import numpy as np


def stream(seed: int, name: str, *index: int) -> np.random.Generator:
    """A generator for the stream `name` (and optional indices, e.g. a frame number)."""
    key = (zlib.crc32(name.encode()), *index)
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=key))


def stream_seed(seed: int, name: str, *index: int) -> int:
    """A 31-bit integer seed for libraries that take one (Mitsuba, FastNoise)."""
    return int(stream(seed, name, *index).integers(0, 2**31 - 1))
