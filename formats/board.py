"""A camera calibration clip's target (`observed/calibration/checkerboard/board.json`).

An inspector films a printed checkerboard before going into the pipe (003). The clip is
`video.mp4` beside this file:

    {"type": "checkerboard", "inner_corners": [columns, rows], "square_m": 0.002,
     "frames": 24}

`inner_corners` counts the corners where four squares meet, along the board's x
(columns) and y (rows); the board's own frame has its origin at the first inner corner,
x along the columns, y along the rows, z into the board (OpenCV's convention).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import read_json_object, write_json

CLIP = "checkerboard"  # observed/calibration/checkerboard/
BOARD = "board.json"


@dataclass(frozen=True)
class Board:
    columns: int  # inner corners along x
    rows: int  # inner corners along y
    square_m: float
    frames: int

    def object_points(self) -> np.ndarray:
        """(rows * columns, 3) corner positions in the board frame, OpenCV's row-major
        order (x fastest), metres."""
        ys, xs = np.mgrid[0 : self.rows, 0 : self.columns]
        pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], -1)
        return pts * self.square_m

    def to_json(self) -> dict:
        return {
            "type": "checkerboard",
            "inner_corners": [self.columns, self.rows],
            "square_m": self.square_m,
            "frames": self.frames,
        }


def write_board(path: Path, board: Board) -> None:
    write_json(Path(path), board.to_json())


def _positive_int(path: Path, field: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 2:
        raise InputError(f"{path}: field {field!r} must be an integer ≥ 2 (got {value!r})")
    return value


def read_board(path: Path) -> Board:
    """The board of a calibration clip; a wrong or missing field is one line naming it."""
    path = Path(path)
    data = read_json_object(path, "a calibration board (type, inner_corners, square_m)")
    if data.get("type") != "checkerboard":
        raise InputError(f"{path}: field 'type' must be 'checkerboard' (got {data.get('type')!r})")
    corners = data.get("inner_corners")
    if not isinstance(corners, list) or len(corners) != 2:
        raise InputError(f"{path}: field 'inner_corners' must be [columns, rows]")
    columns = _positive_int(path, "inner_corners[0]", corners[0])
    rows = _positive_int(path, "inner_corners[1]", corners[1])
    square = data.get("square_m")
    if isinstance(square, bool) or not isinstance(square, int | float) or not 0 < square < 1:
        raise InputError(f"{path}: field 'square_m' must be a number in (0, 1) metres")
    frames = data.get("frames", 0)
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
        raise InputError(f"{path}: field 'frames' must be a non-negative integer")
    return Board(columns, rows, float(square), frames)
