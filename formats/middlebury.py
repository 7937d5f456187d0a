"""Middlebury multi-view stereo image sets with known cameras (`*_par.txt`).

A par file's first line is the number of images; then one line per image:
`name k11 k12 k13 k21 k22 k23 k31 k32 k33 r11 … r33 t1 t2 t3`, the projection being
K [R | t] (R, t: cam_from_world, OpenCV's axes; the image origin top-left). Read strictly:
a missing or malformed entry is a one-line error naming the file and the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .images import common_size


@dataclass(frozen=True)
class KnownView:
    """One image with its camera: K (3, 3), cam_from_world R (3, 3) and t (3,)."""

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t


def parse_par(text: str, source: str) -> list[KnownView]:
    """The views of a par file's text; InputError `source:line: what is wrong` otherwise."""
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise InputError(f"{source}:1: expected the number of images, got an empty line")
    try:
        count = int(lines[0].split()[0])
    except ValueError:
        raise InputError(f"{source}:1: expected the number of images, got {lines[0]!r}") from None
    views: list[KnownView] = []
    for no, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 22:
            raise InputError(
                f"{source}:{no}: expected an image name and 21 numbers (K, R, t), "
                f"got {len(fields)} field(s)"
            )
        try:
            values = np.array([float(v) for v in fields[1:]])
        except ValueError:
            bad = next(v for v in fields[1:] if not _is_number(v))
            raise InputError(f"{source}:{no}: {bad!r} is not a number") from None
        if not np.isfinite(values).all():
            raise InputError(f"{source}:{no}: a value is not finite")
        K, R, t = values[:9].reshape(3, 3), values[9:18].reshape(3, 3), values[18:]
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
            raise InputError(
                f"{source}:{no}: K is not a camera matrix (positive focal, last row 0 0 1)"
            )
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or not math.isclose(
            np.linalg.det(R), 1.0, abs_tol=1e-5
        ):
            raise InputError(f"{source}:{no}: R is not a rotation matrix")
        views.append(KnownView(fields[0], K, R, t))
    if len(views) != count:
        raise InputError(f"{source}:1: says {count} images, the file lists {len(views)}")
    names = [v.name for v in views]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{source}: image(s) listed twice: {', '.join(dup)}")
    return views


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def find_par(folder: Path) -> Path:
    """The one `*_par.txt` of a Middlebury folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    found = sorted(folder.glob("*_par.txt"))
    if len(found) != 1:
        what = "no *_par.txt" if not found else f"{len(found)} *_par.txt files"
        raise InputError(f"{folder}: {what}; a Middlebury image set has exactly one")
    return found[0]


def read_middlebury(folder: Path) -> tuple[list[KnownView], tuple[int, int]]:
    """The views of a Middlebury folder and their common image size (width, height);
    a missing image or images of different sizes are refused, naming them."""
    par = find_par(folder)
    views = parse_par(par.read_text(), str(par))
    return views, common_size(Path(folder), [v.name for v in views], str(par))
