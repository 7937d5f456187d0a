"""Every seed of a dataset, derived from the scene's one seed: the only place seeds are made.

Each use of randomness (motion, sensor noise of frame k, calibration error, the wall's
texture fields, painted features, …) draws from its own stream, named by a path of keys,
so that changing one part of a scene leaves the others as they were, and the same spec and
seed give the same dataset.

Two derivations live here. `stream`/`stream_seed` (numpy's SeedSequence over the CRC-32
of the key path) serve the scene's streams; `sub_seed` (BLAKE2b of the key path) gives
the integer seeds of the wall's noise fields and painted features, which pass them down
to their helpers (`sub_seed(sub_seed(seed, "brick"), "mortar")`). Deriving the textures
through `stream_seed` as well was tried: it draws every wall anew, which changes every
figure the bench has published and left the `tiny` demo at its default seed with 2 of
20 frames registered; so the textures keep their own derivation, pinned by tests.
"""

from __future__ import annotations

import hashlib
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


def sub_seed(seed: int, *keys: object) -> int:
    """A 31-bit seed for a texture field or painted feature: BLAKE2b of the key path."""
    key = "/".join(str(n) for n in (seed, *keys)).encode()
    return int.from_bytes(hashlib.blake2b(key, digest_size=4).digest(), "little") & 0x7FFFFFFF


def generator(seed: int) -> np.random.Generator:
    """numpy's generator for a seed already derived here (a feature's layout)."""
    return np.random.default_rng(seed)
