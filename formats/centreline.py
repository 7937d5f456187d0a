"""truth/centreline.json: the pipe's centreline sampled densely, with its section sizes.

{"s": [...], "points": [[x, y, z], ...], "tangents": [...], "ups": [...], "section":
"round" | "box", "diameters": [...] (round) or "widths"/"heights": [...] (box)}; `ups` is
the θ = 0 direction at each sample. SI units.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .files import read_json_object, write_json

PER_SAMPLE = ("s", "points", "tangents", "ups")
SIZES = {"round": ("diameters",), "box": ("widths", "heights")}


def centreline_json(
    s: np.ndarray,
    points: np.ndarray,
    tangents: np.ndarray,
    ups: np.ndarray,
    section: str,
    sizes: np.ndarray,
) -> dict[str, Any]:
    """The file's content from samples; `sizes` (n, 2) holds (width, height) per sample
    (width = height = diameter for round sections)."""
    out: dict[str, Any] = {
        "s": np.asarray(s).tolist(),
        "points": np.asarray(points).tolist(),
        "tangents": np.asarray(tangents).tolist(),
        "ups": np.asarray(ups).tolist(),
        "section": section,
    }
    sizes = np.asarray(sizes)
    if section == "round":
        out["diameters"] = sizes[:, 0].tolist()
    else:
        out["widths"], out["heights"] = sizes[:, 0].tolist(), sizes[:, 1].tolist()
    return check_centreline(out, "centreline")


def check_centreline(data: dict[str, Any], source: str) -> dict[str, Any]:
    section = data.get("section")
    if section not in SIZES:
        raise InputError(f"{source}: field 'section' must be 'round' or 'box', got {section!r}")
    keys = PER_SAMPLE + SIZES[section]
    for key in keys:
        if not isinstance(data.get(key), list) or not data[key]:
            raise InputError(f"{source}: field {key!r} must be a non-empty list of samples")
    n = len(data["s"])
    for key in keys:
        if len(data[key]) != n:
            raise InputError(f"{source}: field {key!r} has {len(data[key])} samples, 's' has {n}")
    return data


def write_centreline(path: Path, data: dict[str, Any]) -> None:
    write_json(path, check_centreline(data, str(path)))


def read_centreline(path: Path) -> dict[str, Any]:
    return check_centreline(read_json_object(path, "the dataset's centreline"), str(path))
