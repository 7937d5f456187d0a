"""Independent random streams derived from a scene's one seed: the only place seeds are made.

Each use of randomness (wall texture and each of its noise fields, painted features,
motion, sensor noise of frame k, calibration error, …) draws from its own stream, named
by a path of keys, so that changing one part of a scene leaves the others as they were,
and the same spec and seed give the same dataset. A stream's seed can seed a sub-stream
in turn (``stream_seed(stream_seed(seed, "wall"), "brick")``), which is how recipes pass
one seed down to their helpers.
"""

from __future__ import annotations

import operator
import zlib

import numpy as np

Key = str | int


def _spawn_key(keys: tuple[Key, ...]) -> tuple[int, ...]:
    """Names hash to their CRC-32, integers (≥ 0, e.g. a frame number) stand for themselves."""
    return tuple(zlib.crc32(k.encode()) if isinstance(k, str) else operator.index(k) for k in keys)


def stream(seed: int, *keys: Key) -> np.random.Generator:
    """A generator for the stream named by ``keys`` (e.g. ``"noise", k`` for frame k)."""
    sequence = np.random.SeedSequence(entropy=seed, spawn_key=_spawn_key(keys))
    return np.random.default_rng(sequence)


def stream_seed(seed: int, *keys: Key) -> int:
    """A 31-bit integer seed for libraries that take one (Mitsuba, FastNoise)."""
    return int(stream(seed, *keys).integers(0, 2**31 - 1))
