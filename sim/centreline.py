"""The pipe centreline: straight runs, bends and reducers, with the θ = 0 frame along it.

The centreline starts at the world origin. Its frame at each s is (tangent, up, right)
with right = tangent × up, and `up` is the θ = 0 direction. `up` starts as the top of the
section (world +Z projected on the cross-section; world +X where the pipe starts
vertical) and is carried through bends by their rotation, which is parallel transport for
these planar arcs: through bends in a horizontal or a vertical plane it stays on the
top of the section wherever the pipe is not vertical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formats.centreline import centreline_json

from .spec import Bend, Pipe, Reducer


def rotation_about(axis: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    """Rodrigues rotation matrices, shape (..., 3, 3), about a unit axis."""
    angle = np.asarray(angle, dtype=np.float64)
    k = np.asarray(axis, dtype=np.float64)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


@dataclass(frozen=True)
class Piece:
    """One segment of the centreline, in world coordinates."""

    kind: str  # "straight" | "bend" | "reducer"
    s0: float
    length: float
    p0: np.ndarray
    t0: np.ndarray
    u0: np.ndarray
    size0: tuple[float, float]  # (width, height); round sections use (d, d)
    size1: tuple[float, float]
    bend_dir: np.ndarray | None = None  # unit vector toward the bend centre
    radius: float = 0.0


@dataclass(frozen=True)
class Centreline:
    pieces: tuple[Piece, ...]
    section: str
    ovality: float = 0.0  # round sections: (Dmax - Dmin) / D, an ellipse of mean diameter D
    ovality_angle: float = 0.0  # θ of the major axis

    @property
    def oval(self) -> tuple[float, float]:
        return self.ovality, self.ovality_angle

    @property
    def length(self) -> float:
        last = self.pieces[-1]
        return last.s0 + last.length

    def _piece_index(self, s: np.ndarray) -> np.ndarray:
        starts = np.array([p.s0 for p in self.pieces])
        return np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(self.pieces) - 1)

    def frames(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points, tangents and ups at arc lengths s (each (N, 3))."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        pts, tan, ups = (np.empty(s.shape + (3,)) for _ in range(3))
        idx = self._piece_index(s)
        for k, piece in enumerate(self.pieces):
            m = idx == k
            if not m.any():
                continue
            ds = s[m] - piece.s0
            if piece.kind == "bend":
                axis = np.cross(piece.t0, piece.bend_dir)
                rot = rotation_about(axis, ds / piece.radius)
                centre = piece.p0 + piece.radius * piece.bend_dir
                pts[m] = centre + rot @ (piece.p0 - centre)
                tan[m] = rot @ piece.t0
                ups[m] = rot @ piece.u0
            else:
                pts[m] = piece.p0 + ds[:, None] * piece.t0
                tan[m] = piece.t0
                ups[m] = piece.u0
        return pts, tan, ups

    def size(self, s: np.ndarray) -> np.ndarray:
        """Section (width, height) at arc lengths s, shape (N, 2); round: (d, d)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        out = np.empty(s.shape + (2,))
        idx = self._piece_index(s)
        for k, piece in enumerate(self.pieces):
            m = idx == k
            a = np.clip((s[m] - piece.s0) / piece.length, 0.0, 1.0)[:, None]
            out[m] = (1 - a) * np.array(piece.size0) + a * np.array(piece.size1)
        return out

    def perimeter(self, s: np.ndarray) -> np.ndarray:
        wh = self.size(s)
        if self.section == "round":
            # Ramanujan's ellipse perimeter, semi-axes D/2 (1 ± ovality/2).
            h = (self.ovality / 2) ** 2
            return math.pi * wh[:, 0] * (1 + 3 * h / (10 + math.sqrt(4 - 3 * h)))
        return 2.0 * (wh[:, 0] + wh[:, 1])

    def breakpoints(self) -> np.ndarray:
        """s at every piece boundary, start and end included."""
        return np.array([p.s0 for p in self.pieces] + [self.length])


def initial_frame(heading: float, inclination: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.array(
        [
            math.cos(inclination) * math.cos(heading),
            math.cos(inclination) * math.sin(heading),
            math.sin(inclination),
        ]
    )
    z = np.array([0.0, 0.0, 1.0])
    up = z - t.dot(z) * t
    if np.linalg.norm(up) < 1e-9:  # vertical start: θ = 0 along world +X
        up = np.array([1.0, 0.0, 0.0]) - t[0] * t
    return t, up / np.linalg.norm(up)


def _turn_direction(toward: str, t: np.ndarray, u: np.ndarray) -> np.ndarray:
    right = np.cross(t, u)
    return {"up": u, "down": -u, "right": right, "left": -right}[toward]


def build_centreline(pipe: Pipe) -> Centreline:
    """Centreline pieces of a pipe spec, in world coordinates."""
    t, u = initial_frame(pipe.heading, pipe.inclination)
    p = np.zeros(3)
    s0 = 0.0
    size = (pipe.diameter, pipe.diameter) if pipe.section == "round" else (pipe.width, pipe.height)
    pieces = []
    for seg in pipe.segments:
        if isinstance(seg, Bend):
            b = _turn_direction(seg.toward, t, u)
            length = seg.radius * seg.angle
            piece = Piece("bend", s0, length, p, t, u, size, size, b, seg.radius)
            cl = Centreline((piece,), pipe.section)
            p_end, t_end, u_end = (a[0] for a in cl.frames(np.array([s0 + length])))
        else:
            new = size
            if isinstance(seg, Reducer):
                new = (seg.diameter, seg.diameter) if seg.diameter else (seg.width, seg.height)
            length = seg.length
            piece = Piece(seg.type, s0, length, p, t, u, size, new)
            size = new
            p_end, t_end, u_end = p + length * t, t, u
        pieces.append(piece)
        # Re-orthonormalise so long chains of bends do not drift.
        t = t_end / np.linalg.norm(t_end)
        u = u_end - u_end.dot(t) * t
        u /= np.linalg.norm(u)
        p, s0 = p_end, s0 + length
    return Centreline(tuple(pieces), pipe.section, pipe.ovality, pipe.ovality_angle)


def sample_centreline(cl: Centreline, spacing: float) -> dict:
    """Dense samples for truth/centreline.json (SI units)."""
    n = max(2, int(math.ceil(cl.length / spacing)) + 1)
    s = np.unique(np.concatenate([np.linspace(0.0, cl.length, n), cl.breakpoints()]))
    pts, tan, ups = cl.frames(s)
    return centreline_json(s, pts, tan, ups, cl.section, cl.size(s))
