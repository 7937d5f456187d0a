"""The positions a stepping robot reports (002: a KUKA arm, 0.5 mm steps): `observed/steps.json`.

A profiler driven by a robot is not pushed by hand: the robot moves the probe along its
own optical axis and stops for each frame, and its controller logs where. The file holds
one position per video frame, the distance travelled along the optical axis of the first
frame since that frame (metres, first value 0), as the robot's log gives it:

    {"direction": "optical_axis", "step_m": 0.0005, "positions_m": [0.0, 0.0005, ...]}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import read_json_object, write_json

DIRECTIONS = ("optical_axis",)


@dataclass(frozen=True)
class Steps:
    step_m: float
    positions_m: np.ndarray  # (frames,) metres along the first frame's optical axis
    direction: str = "optical_axis"


def write_steps(path: Path, steps: Steps) -> None:
    write_json(
        path,
        {
            "direction": steps.direction,
            "step_m": steps.step_m,
            "positions_m": [float(p) for p in steps.positions_m],
        },
    )


def read_steps(path: Path) -> Steps:
    path = Path(path)
    data = read_json_object(path, "robot steps (direction, step_m, positions_m)")
    direction = data.get("direction", "optical_axis")
    if direction not in DIRECTIONS:
        raise InputError(
            f"{path}: field 'direction' must be one of {DIRECTIONS}, got {direction!r}"
        )
    step = data.get("step_m")
    if isinstance(step, bool) or not isinstance(step, int | float) or not step > 0:
        raise InputError(f"{path}: field 'step_m' must be a number > 0 (metres), got {step!r}")
    positions = data.get("positions_m")
    if (
        not isinstance(positions, list)
        or not positions
        or not all(isinstance(p, int | float) and not isinstance(p, bool) for p in positions)
        or not all(math.isfinite(p) for p in positions)
    ):
        raise InputError(
            f"{path}: field 'positions_m' must be a non-empty list of numbers (metres)"
        )
    return Steps(float(step), np.asarray(positions, float), direction)
