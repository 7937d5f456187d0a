"""The camera's calibration clip (003): a checkerboard filmed through the probe's camera.

No Mitsuba here: the board's texture, the views of it and the files that describe it.
The camera stays at the origin (world = camera frame, OpenCV axes) and the board moves,
so only the board's transform changes per frame. Views are drawn as an inspector holds a
board: the nearest fills `fill` of the field of view, the farthest 1.6 times as far, the
board wanders over the usable image and tilts up to `max_tilt`; every square, the white
margin included, stays inside the image so a detector sees the whole board.

observed/calibration/checkerboard/ holds `video.mp4` and `board.json` (formats/board.py);
truth/calibration/checkerboard/views.json holds cam_from_board of every frame.
"""

from __future__ import annotations

import math

import numpy as np

from formats.board import Board

from .camera_models import CameraModel, project
from .spec import CalibrationClip

TEXELS_PER_SQUARE = 64
MARGIN_SQUARES = 1  # white paper around the printed squares
WHITE, BLACK = 0.80, 0.03  # matte paper and toner, linear albedo
MAX_DRAWS = 400
VIEWS = "views.json"  # truth/calibration/checkerboard/


def clip_board(clip: CalibrationClip) -> Board:
    return Board(clip.inner_corners[0], clip.inner_corners[1], clip.square, clip.frames)


def board_outline(board: Board) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corner (board frame, m) of the paper, margin included."""
    sq = board.square_m
    pad = (1 + MARGIN_SQUARES) * sq
    lo = np.array([-pad, -pad])
    hi = np.array([(board.columns - 1) * sq + pad, (board.rows - 1) * sq + pad])
    return lo, hi


def board_texture(board: Board) -> np.ndarray:
    """Albedo (H, W) of the paper, row 0 at the outline's lower y, column 0 at lower x.

    Square (i, j) of the printed grid is black when i + j is even, so the square touching
    the first inner corner's upper left is black (as OpenCV's sample boards print).
    """
    n = TEXELS_PER_SQUARE
    cols = board.columns + 1 + 2 * MARGIN_SQUARES
    rows = board.rows + 1 + 2 * MARGIN_SQUARES
    sy = np.arange(rows * n) // n - MARGIN_SQUARES
    sx = np.arange(cols * n) // n - MARGIN_SQUARES
    inside_y = (sy >= 0) & (sy <= board.rows)
    inside_x = (sx >= 0) & (sx <= board.columns)
    black = ((sy[:, None] + sx[None, :]) % 2 == 0) & inside_y[:, None] & inside_x[None, :]
    return np.where(black, BLACK, WHITE).astype(np.float32)


def half_field(cam: CameraModel) -> float:
    """Half-angle of the largest cone about the optical axis that the image holds."""
    p = cam.params
    if cam.model == "PINHOLE":
        return math.atan(min(p[2], cam.width - p[2], p[3], cam.height - p[3]) / max(p[0], p[1]))
    r = min(p[2], cam.width - p[2], p[3], cam.height - p[3])
    # Along the shorter image axis, the angle whose distorted radius reaches the edge.
    theta = np.linspace(0, min(cam.max_theta, math.radians(89)), 2000)
    u, _ = project(cam, np.sin(theta), np.zeros_like(theta), np.cos(theta))
    inside = np.abs(u - p[2]) <= r
    return float(theta[inside].max())


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _facing(direction: np.ndarray) -> np.ndarray:
    """Board axes (columns: x, y, z) with z along `direction` and x near the camera's x."""
    z = direction / np.linalg.norm(direction)
    x = np.array([1.0, 0, 0]) - z[0] * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], 1)


def paper_corners(board: Board) -> np.ndarray:
    lo, hi = board_outline(board)
    return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])


def view_fits(cam: CameraModel, board: Board, cam_from_board: np.ndarray, margin: float) -> bool:
    """Whether the whole paper is in the image (`margin` px inside) and seen from the front
    at no more than 75° incidence."""
    r, t = cam_from_board[:3, :3], cam_from_board[:3, 3]
    lo, hi = board_outline(board)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 9), np.linspace(lo[1], hi[1], 9))
    pts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], -1) @ r.T + t
    if (pts[:, 2] <= 0).any():
        return False
    view = -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    if (view @ -r[:, 2]).min() < math.cos(math.radians(75)):
        return False
    u, v = project(cam, *pts.T)
    inside = (u >= margin) & (u <= cam.width - margin) & (v >= margin) & (v <= cam.height - margin)
    if cam.model == "OPENCV_FISHEYE":
        theta = np.arctan2(np.hypot(pts[:, 0], pts[:, 1]), pts[:, 2])
        inside &= theta <= cam.max_theta - 0.02
    return bool(inside.all())


def board_views(cam: CameraModel, clip: CalibrationClip, rng: np.random.Generator) -> np.ndarray:
    """cam_from_board (frames, 4, 4): the first view square-on at the centre, then drawn."""
    board = clip_board(clip)
    lo, hi = board_outline(board)
    centre = np.array([*(lo + hi) / 2, 0.0])
    radius = float(np.linalg.norm(hi - lo)) / 2
    field = half_field(cam)
    near = radius / math.tan(clip.fill * field)
    margin = 0.02 * min(cam.width, cam.height)
    views = []
    for k in range(clip.frames):
        for _ in range(MAX_DRAWS):
            if k == 0:
                dist, off, azim, tilt, spin = near * 1.2, 0.0, 0.0, 0.0, 0.0
            else:
                dist = near * rng.uniform(1.0, 1.6)
                # Views crowd toward the rim, where distortion is largest and a fit
                # extrapolates worst; the fit check keeps the paper inside.
                off = field * rng.uniform(0, 1) ** 0.3
                azim, spin = rng.uniform(0, 2 * math.pi), rng.uniform(-0.5, 0.5)
                tilt = clip.max_tilt * rng.uniform(0.3, 1.0)
            d = np.array([math.sin(off) * math.cos(azim), math.sin(off) * math.sin(azim)])
            direction = np.array([*d, math.cos(off)])
            rot = _facing(direction)
            tilt_axis = rot @ np.array([math.cos(azim + 1.3), math.sin(azim + 1.3), 0.0])
            rot = _rotation(tilt_axis, tilt) @ _rotation(direction, spin) @ rot
            pose = np.eye(4)
            pose[:3, :3] = rot
            pose[:3, 3] = dist * direction - rot @ centre
            if view_fits(cam, board, pose, margin):
                views.append(pose)
                break
        else:
            raise ValueError(
                f"probe.camera.calibration_clip: no view of the board fits the image after "
                f"{MAX_DRAWS} draws (frame {k}); make 'fill' smaller"
            )
    return np.stack(views)
