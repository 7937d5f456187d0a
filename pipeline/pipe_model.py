"""The fitted pipe: a smooth centreline through the fitted sections, with (s, θ) on it.

Pure NumPy. The pipeline's own wall coordinates follow DESIGN.md's convention — s along
the centreline, θ from the top clockwise looking along +s, box sections by perimeter
position from the top centre — but its origin is its own: s = 0 where the first section
starts, θ = 0 toward the first camera's image top (the inspector holds the scope
upright), carried along the pipe by parallel transport. A panorama can therefore differ
from the truth atlas by a global shift in s and θ, which the bench leaves free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .fitting import Section, perpendicular_basis


def box_point(f: np.ndarray, width: float, height: float) -> np.ndarray:
    """Section-plane points (x right, y up) at perimeter fractions f of a w × h box,
    from the top centre clockwise (toward +x) — DESIGN.md's perimeter position."""
    w2, h2 = width / 2, height / 2
    p = np.mod(np.asarray(f, dtype=np.float64), 1.0) * 2 * (width + height)
    b = np.cumsum([w2, height, width, height])
    x = np.select(
        [p < b[0], p < b[1], p < b[2], p < b[3]],
        [p, np.full_like(p, w2), w2 - (p - b[1]), np.full_like(p, -w2)],
        default=-w2 + (p - b[3]),
    )
    y = np.select(
        [p < b[0], p < b[1], p < b[2], p < b[3]],
        [np.full_like(p, h2), h2 - (p - b[0]), np.full_like(p, -h2), -h2 + (p - b[2])],
        default=np.full_like(p, h2),
    )
    return np.stack([x, y], axis=-1)


@dataclass
class PipeModel:
    section: str
    s: np.ndarray  # (N,) arc length samples
    points: np.ndarray  # (N, 3)
    tangents: np.ndarray  # (N, 3)
    ups: np.ndarray  # (N, 3) θ = 0 direction
    radius: float | None = None
    width: float | None = None
    height: float | None = None

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def perimeter(self) -> float:
        if self.section == "round":
            return 2 * math.pi * self.radius
        return 2 * (self.width + self.height)

    @classmethod
    def straight(cls, length: float, radius: float, spacing: float) -> PipeModel:
        """A straight round pipe along +X from the origin, θ = 0 toward +Z (tests, benchmarks)."""
        s = np.linspace(0.0, length, max(2, int(math.ceil(length / spacing)) + 1))
        n = len(s)
        return cls(
            "round",
            s,
            np.stack([s, np.zeros(n), np.zeros(n)], 1),
            np.tile([1.0, 0.0, 0.0], (n, 1)),
            np.tile([0.0, 0.0, 1.0], (n, 1)),
            radius=radius,
        )

    @classmethod
    def from_sections(cls, sections: list[Section], up_hint: np.ndarray, spacing: float):
        """A centreline through the section middles, tangent to their axes (cubic Hermite),
        extended half a slice beyond the first and last ones, resampled every `spacing`."""
        knots = [sections[0].centre - sections[0].axis * 0.5 * (sections[0].s1 - sections[0].s0)]
        tans = [sections[0].axis]
        for sec in sections:
            knots.append(sec.centre)
            tans.append(sec.axis)
        last = sections[-1]
        knots.append(last.centre + last.axis * 0.5 * (last.s1 - last.s0))
        tans.append(last.axis)
        dense = [knots[0][None]]
        for k in range(len(knots) - 1):
            p0, p1, t0, t1 = knots[k], knots[k + 1], tans[k], tans[k + 1]
            d = np.linalg.norm(p1 - p0)
            n = max(2, int(math.ceil(d / spacing)) + 1)
            u = np.linspace(0, 1, n)[1:, None]
            h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
            h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
            dense.append(h00 * p0 + h10 * d * t0 + h01 * p1 + h11 * d * t1)
        pts = np.concatenate(dense)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        tan = np.gradient(pts, s, axis=0)
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        first_up = (
            sections[0].up
            if sections[0].radius is None
            else perpendicular_basis(tan[0], up_hint)[0]
        )
        ups = parallel_transport(tan, first_up)
        return cls(
            "round" if sections[0].radius is not None else "box",
            s,
            pts,
            tan,
            ups,
            radius=sections[0].radius,
            width=sections[0].width,
            height=sections[0].height,
        )

    def extended(self, before: float, after: float, spacing: float) -> PipeModel:
        """The model continued straight past its ends (along its end tangents).

        Sections exist only where SfM found points, but the frames see the wall from the
        first camera to well ahead of the last one.
        """
        nb = int(math.ceil(before / spacing)) if before > 0 else 0
        na = int(math.ceil(after / spacing)) if after > 0 else 0
        tb = np.linspace(before, 0, nb, endpoint=False)[:, None] if nb else np.zeros((0, 1))
        ta = np.linspace(0, after, na + 1)[1:, None] if na else np.zeros((0, 1))
        pts = np.concatenate(
            [
                self.points[0] - tb * self.tangents[0],
                self.points,
                self.points[-1] + ta * self.tangents[-1],
            ]
        )
        tan = np.concatenate(
            [
                np.repeat(self.tangents[:1], nb, 0),
                self.tangents,
                np.repeat(self.tangents[-1:], na, 0),
            ]
        )
        ups = np.concatenate(
            [np.repeat(self.ups[:1], nb, 0), self.ups, np.repeat(self.ups[-1:], na, 0)]
        )
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        return PipeModel(self.section, s, pts, tan, ups, self.radius, self.width, self.height)

    def beyond_ends(self, pts: np.ndarray) -> tuple[float, float]:
        """How far the points lie before the start and past the end, along the end tangents."""
        before = float(np.max((self.points[0] - pts) @ self.tangents[0], initial=0.0))
        after = float(np.max((pts - self.points[-1]) @ self.tangents[-1], initial=0.0))
        return before, after

    def frames(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(s, dtype=np.float64), self.s[0], self.s[-1])
        pts = np.stack([np.interp(s, self.s, self.points[:, k]) for k in range(3)], -1)
        tan = np.stack([np.interp(s, self.s, self.tangents[:, k]) for k in range(3)], -1)
        up = np.stack([np.interp(s, self.s, self.ups[:, k]) for k in range(3)], -1)
        tan /= np.linalg.norm(tan, axis=-1, keepdims=True)
        up -= (up * tan).sum(-1, keepdims=True) * tan
        up /= np.linalg.norm(up, axis=-1, keepdims=True)
        return pts, tan, up

    def section_xy(self, f: np.ndarray) -> np.ndarray:
        """Section-plane points (x right, y up) at perimeter fractions f."""
        if self.section == "round":
            phi = 2 * math.pi * np.asarray(f)
            return self.radius * np.stack([np.sin(phi), np.cos(phi)], -1)
        return box_point(f, self.width, self.height)

    def wall_points(self, s: np.ndarray, f: np.ndarray) -> np.ndarray:
        """World points of the fitted wall on the grid rows s (R,) × fractions f (C,)."""
        pts, tan, up = self.frames(s)
        right = np.cross(tan, up)
        xy = self.section_xy(f)  # (C, 2)
        return pts[:, None] + xy[None, :, :1] * right[:, None] + xy[None, :, 1:] * up[:, None]

    def project(self, pts: np.ndarray) -> np.ndarray:
        """s of the nearest centreline sample to each point (N, 3), refined linearly."""
        pts = np.atleast_2d(pts)
        i = np.concatenate(
            [
                np.argmin(np.linalg.norm(chunk[:, None] - self.points[None], axis=2), axis=1)
                for chunk in np.array_split(pts, max(1, len(pts) // 2048))
            ]
        )
        t = ((pts - self.points[i]) * self.tangents[i]).sum(1)
        return np.clip(self.s[i] + t, self.s[0], self.s[-1])

    def to_json(self) -> dict:
        out = {
            "section": self.section,
            "s": self.s.tolist(),
            "points": self.points.tolist(),
            "tangents": self.tangents.tolist(),
            "ups": self.ups.tolist(),
        }
        if self.section == "round":
            out["radius"] = self.radius
        else:
            out.update(width=self.width, height=self.height)
        return out

    @classmethod
    def from_json(cls, d: dict) -> PipeModel:
        return cls(
            d["section"],
            np.array(d["s"]),
            np.array(d["points"]),
            np.array(d["tangents"]),
            np.array(d["ups"]),
            radius=d.get("radius"),
            width=d.get("width"),
            height=d.get("height"),
        )


def parallel_transport(tangents: np.ndarray, up0: np.ndarray) -> np.ndarray:
    """Carry `up0` along a sampled curve with the least rotation (a rotation-minimising
    frame by projection): θ = 0 does not twist around the pipe."""
    ups = np.empty_like(tangents)
    u = up0 - up0.dot(tangents[0]) * tangents[0]
    u /= np.linalg.norm(u)
    ups[0] = u
    for k in range(1, len(tangents)):
        u = u - u.dot(tangents[k]) * tangents[k]
        u /= np.linalg.norm(u)
        ups[k] = u
    return ups
