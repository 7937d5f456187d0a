"""The (s, θ) pixel mapping of the truth atlas and of every panorama (DESIGN.md).

Pixel (row i, column j), centre at (i + 0.5, j + 0.5), lies at s = s_start_m +
(i + 0.5) / px_per_m and at perimeter position (j + 0.5) / px_per_m from θ = 0; rows run
along the pipe, columns around it. `perimeter_m` is the largest perimeter (a reducer's
rows span their own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .files import read_json_object

COORDS = "s-theta"
NUMBERS = ("px_per_m", "s_start_m", "perimeter_m", "width_px")


@dataclass(frozen=True)
class SThetaGrid:
    px_per_m: float
    s_start_m: float
    perimeter_m: float
    width_px: int
    height_px: int | None = None
    section: str | None = None

    def row_s(self, rows: int | None = None) -> np.ndarray:
        """s of each row centre (m)."""
        n = self.height_px if rows is None else rows
        return self.s_start_m + (np.arange(n) + 0.5) / self.px_per_m

    def col_fraction(self) -> np.ndarray:
        """Perimeter fraction of each column centre, in [0, 1)."""
        return (np.arange(self.width_px) + 0.5) / self.width_px

    @property
    def cell_area_m2(self) -> float:
        """Wall area of one pixel at the largest perimeter."""
        return (self.perimeter_m / self.width_px) / self.px_per_m

    def to_json(self, **extra: Any) -> dict[str, Any]:
        out: dict[str, Any] = {
            "coords": COORDS,
            "px_per_m": self.px_per_m,
            "s_start_m": self.s_start_m,
            "perimeter_m": self.perimeter_m,
            "width_px": self.width_px,
        }
        if self.height_px is not None:
            out["height_px"] = self.height_px
        if self.section is not None:
            out["section"] = self.section
        return out | extra

    @classmethod
    def from_json(cls, data: dict[str, Any], source: str) -> SThetaGrid:
        """The grid of an atlas.json or panorama.json; InputError naming the field."""
        for key in NUMBERS:
            value = data.get(key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(
                    f"{source}: field {key!r} must be a number, got {value!r} (an (s, θ) grid "
                    f"json has {', '.join(NUMBERS)})"
                )
            if not math.isfinite(value) or (key != "s_start_m" and value <= 0):
                raise InputError(f"{source}: field {key!r} must be a positive number, got {value}")
        if data.get("coords", COORDS) != COORDS:
            raise InputError(f"{source}: field 'coords' must be {COORDS!r}, got {data['coords']!r}")
        height = data.get("height_px")
        return cls(
            float(data["px_per_m"]),
            float(data["s_start_m"]),
            float(data["perimeter_m"]),
            int(data["width_px"]),
            None if height is None else int(height),
            data.get("section"),
        )


def read_grid(path: Path, what: str = "an (s, θ) grid json") -> tuple[SThetaGrid, dict[str, Any]]:
    """The grid of a json file and the file's whole content."""
    data = read_json_object(path, what)
    return SThetaGrid.from_json(data, str(path)), data
