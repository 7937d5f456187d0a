"""Fitting pipe sections to point clouds: cylinders and cuboids, robust, sliced along a path.

Pure NumPy. A section is an axis (point and unit direction) with a cross-section: a
radius (round) or a width × height box whose `up` is the direction of its height. Fits
minimise a robust (Huber, scale from the MAD) sum of point-to-surface distances with
Levenberg-Marquardt; the size can be fixed (the secondary fit of 001, where the known
size is imposed) or free (to measure a size, e.g. for scale).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Section:
    """A fitted piece of pipe."""

    centre: np.ndarray  # (3,) a point on the axis, the middle of the slice
    axis: np.ndarray  # (3,) unit direction, along increasing s
    up: np.ndarray  # (3,) unit, perpendicular to axis: box height direction / θ = 0 hint
    s0: float  # slice start along the path
    s1: float  # slice end
    radius: float | None = None
    width: float | None = None
    height: float | None = None
    rms: float = float("nan")  # robust RMS residual of the inliers
    n_points: int = 0
    inliers: float = 0.0  # fraction of the slice's points kept

    def to_json(self) -> dict:
        out = {
            "centre": self.centre.tolist(),
            "axis": self.axis.tolist(),
            "up": self.up.tolist(),
            "s0": self.s0,
            "s1": self.s1,
            "rms": self.rms,
            "n_points": self.n_points,
            "inliers": self.inliers,
        }
        if self.radius is not None:
            out["radius"] = self.radius
        else:
            out.update(width=self.width, height=self.height)
        return out

    @classmethod
    def from_json(cls, d: dict) -> Section:
        return cls(
            centre=np.array(d["centre"]),
            axis=np.array(d["axis"]),
            up=np.array(d["up"]),
            s0=d["s0"],
            s1=d["s1"],
            radius=d.get("radius"),
            width=d.get("width"),
            height=d.get("height"),
            rms=d.get("rms", float("nan")),
            n_points=d.get("n_points", 0),
            inliers=d.get("inliers", 0.0),
        )


def perpendicular_basis(axis: np.ndarray, hint: np.ndarray | None = None):
    """Two unit vectors completing `axis` to a right-handed frame (first one near `hint`)."""
    a = axis / np.linalg.norm(axis)
    h = hint if hint is not None else (np.array([0.0, 0, 1]) if abs(a[2]) < 0.9 else np.eye(3)[0])
    e1 = h - h.dot(a) * a
    if np.linalg.norm(e1) < 1e-9:
        e1 = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _huber_weights(r: np.ndarray, scale: float, k: float = 1.345) -> np.ndarray:
    a = np.abs(r) / max(scale, 1e-12)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def robust_scale(r: np.ndarray) -> float:
    return 1.4826 * float(np.median(np.abs(r - np.median(r)))) + 1e-12


def _levenberg_marquardt(residual, x0: np.ndarray, iterations: int = 40) -> tuple:
    """Minimise a Huber-weighted sum of squares of `residual(x)`; numeric Jacobian."""
    x = x0.astype(np.float64).copy()
    lam = 1e-3
    r = residual(x)
    scale = robust_scale(r)
    for _ in range(iterations):
        w = _huber_weights(r, scale)
        eps = 1e-6 * max(1.0, float(np.abs(x).max()))
        jac = np.stack([(residual(x + eps * e) - r) / eps for e in np.eye(len(x))], axis=1)
        jtw = jac.T * w
        g = jtw @ r
        h = jtw @ jac
        cost = float(w @ r**2)
        improved = False
        for _ in range(10):
            step = np.linalg.solve(h + lam * np.diag(np.diag(h) + 1e-12), -g)
            r_new = residual(x + step)
            if float(_huber_weights(r_new, scale) @ r_new**2) < cost:
                x, r, lam, improved = x + step, r_new, lam * 0.3, True
                break
            lam *= 10
        scale = robust_scale(r)
        if not improved or np.linalg.norm(step) < 1e-10 * (1 + np.linalg.norm(x)):
            break
    return x, r


def _axis_from(params: np.ndarray, c0: np.ndarray, a0: np.ndarray, e1: np.ndarray, e2: np.ndarray):
    a = a0 + params[0] * e1 + params[1] * e2
    a /= np.linalg.norm(a)
    c = c0 + params[2] * e1 + params[3] * e2
    return c, a


def cylinder_residuals(points: np.ndarray, centre, axis, radius) -> np.ndarray:
    d = points - centre
    radial = d - np.outer(d @ axis, axis)
    return np.linalg.norm(radial, axis=1) - radius


def box_residuals(points, centre, axis, up, width, height) -> np.ndarray:
    """Distance from each point to the nearest side of the box section (0 on the wall)."""
    d = points - centre
    right = np.cross(axis, up)
    x, y = d @ right, d @ up
    dx, dy = np.abs(x) - width / 2, np.abs(y) - height / 2
    outside = np.hypot(np.maximum(dx, 0), np.maximum(dy, 0))
    inside = np.minimum(np.maximum(dx, dy), 0.0)
    return outside + inside


def fit_cylinder(
    points: np.ndarray,
    centre0: np.ndarray,
    axis0: np.ndarray,
    radius: float | None = None,
    radius0: float | None = None,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Robust cylinder fit; `radius` fixes the radius, else it is fitted (from `radius0`).

    Returns centre (projected to the points' middle along the axis), axis, radius and
    the residuals.
    """
    a0 = axis0 / np.linalg.norm(axis0)
    e1, e2 = perpendicular_basis(a0)
    free = radius is None
    r0 = (
        radius0
        if radius0 is not None
        else float(
            np.median(
                np.linalg.norm((points - centre0) - np.outer((points - centre0) @ a0, a0), axis=1)
            )
        )
    )

    def residual(p):
        c, a = _axis_from(p, centre0, a0, e1, e2)
        return cylinder_residuals(points, c, a, p[4] if free else radius)

    x0 = np.zeros(5 if free else 4)
    if free:
        x0[4] = r0
    x, r = _levenberg_marquardt(residual, x0)
    c, a = _axis_from(x, centre0, a0, e1, e2)
    if a @ a0 < 0:
        a = -a
    c = c + ((points - c) @ a).mean() * a
    return c, a, float(x[4] if free else radius), r


def fit_box(
    points: np.ndarray,
    centre0: np.ndarray,
    axis0: np.ndarray,
    up0: np.ndarray,
    width: float,
    height: float,
    free_scale: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
    """Robust cuboid-section fit of a width × height box (scaled by a fitted factor when
    `free_scale`); returns centre, axis, up, the scale factor and the residuals."""
    a0 = axis0 / np.linalg.norm(axis0)
    e1, e2 = perpendicular_basis(a0, up0)

    def frame(p):
        c, a = _axis_from(p, centre0, a0, e1, e2)
        u1, u2 = perpendicular_basis(a, e1)
        up = math.cos(p[4]) * u1 + math.sin(p[4]) * u2
        return c, a, up

    def residual(p):
        c, a, up = frame(p)
        k = p[5] if free_scale else 1.0
        return box_residuals(points, c, a, up, k * width, k * height)

    x0 = np.zeros(6 if free_scale else 5)
    if free_scale:
        x0[5] = 1.0
    x, r = _levenberg_marquardt(residual, x0)
    c, a, up = frame(x)
    if a @ a0 < 0:
        a = -a
    c = c + ((points - c) @ a).mean() * a
    return c, a, up, float(x[5] if free_scale else 1.0), r


# --------------------------------------------------------------------------- paths, slices


@dataclass
class Path3:
    """A polyline with arc length, e.g. the smoothed camera path."""

    points: np.ndarray  # (N, 3)
    s: np.ndarray  # (N,)

    @classmethod
    def through(cls, points: np.ndarray) -> Path3:
        seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
        return cls(points, np.concatenate([[0.0], np.cumsum(seg)]))

    def tangent(self, s: float) -> np.ndarray:
        i = int(np.clip(np.searchsorted(self.s, s) - 1, 0, len(self.s) - 2))
        t = self.points[i + 1] - self.points[i]
        return t / np.linalg.norm(t)

    def at(self, s: float) -> np.ndarray:
        return np.array([np.interp(s, self.s, self.points[:, k]) for k in range(3)])

    def project(self, pts: np.ndarray) -> np.ndarray:
        """Arc length of the nearest point of the path for each of `pts` (N, 3)."""
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        best_s = np.zeros(len(pts))
        best_d = np.full(len(pts), np.inf)
        for k in range(len(a)):
            t = np.clip(((pts - a[k]) @ ab[k]) / max(ab[k] @ ab[k], 1e-300), 0, 1)
            d = np.linalg.norm(pts - (a[k] + np.outer(t, ab[k])), axis=1)
            better = d < best_d
            best_d[better] = d[better]
            best_s[better] = self.s[k] + t[better] * (self.s[k + 1] - self.s[k])
        return best_s


def smooth_path(centres: np.ndarray, spacing: float) -> Path3:
    """Camera centres (in travel order) → a path resampled every `spacing`, smoothed
    over about one spacing, so shake and offset changes do not bend it."""
    raw = Path3.through(centres)
    n = max(2, int(raw.s[-1] / spacing) + 1)
    s = np.linspace(0.0, raw.s[-1], n)
    pts = np.stack([np.interp(s, raw.s, centres[:, k]) for k in range(3)], axis=1)
    if n >= 5:
        kernel = np.array([1, 2, 3, 2, 1], float) / 9
        padded = np.concatenate([pts[:1].repeat(2, 0), pts, pts[-1:].repeat(2, 0)])
        pts = np.stack([np.convolve(padded[:, k], kernel, "valid") for k in range(3)], axis=1)
        pts[0], pts[-1] = raw.points[0], raw.points[-1]
    return Path3.through(pts)


def extend_path(path: Path3, before: float, after: float) -> Path3:
    """The path continued straight past its ends: a forward-looking camera sees the wall
    ahead of where it stops, and that wall needs sections too."""
    t0 = path.points[1] - path.points[0]
    t1 = path.points[-1] - path.points[-2]
    t0, t1 = t0 / np.linalg.norm(t0), t1 / np.linalg.norm(t1)
    pts = np.concatenate(
        [[path.points[0] - before * t0], path.points, [path.points[-1] + after * t1]]
    )
    return Path3.through(pts)


def slice_ranges(length: float, slice_length: float, start: float = 0.0) -> list[tuple]:
    """Consecutive [s0, s1) slices covering [start, length]; the last one absorbs the rest."""
    n = max(1, int(round((length - start) / slice_length)))
    edges = np.linspace(start, length, n + 1)
    return list(zip(edges[:-1], edges[1:], strict=True))


def _fit_one(pts, section, centre0, axis0, up_hint, radius, width, height, free_radius, s0, s1):
    if section == "round":
        c, a, r, res = fit_cylinder(
            pts, centre0, axis0, radius=None if free_radius else radius, radius0=radius
        )
        return Section(c, a, perpendicular_basis(a, up_hint)[0], s0, s1, radius=r), res
    up0 = perpendicular_basis(axis0, up_hint)[0]
    # An oblong box started a quarter turn off converges there, its sides swapped (on
    # stress-duct-bend the first two free-size sections of a 30 × 20 mm duct came out
    # 1.5 times too large and bent the local scale): try both, keep the closer fit.
    tries = [up0] if width == height else [up0, np.cross(axis0 / np.linalg.norm(axis0), up0)]
    fits = [fit_box(pts, centre0, axis0, up, width, height, free_scale=free_radius) for up in tries]
    c, a, up, k, res = min(fits, key=lambda f: float(np.median(np.abs(f[4]))))
    return Section(c, a, up, s0, s1, width=k * width, height=k * height), res


def _residuals(points: np.ndarray, sec: Section) -> np.ndarray:
    if sec.radius is not None:
        return cylinder_residuals(points, sec.centre, sec.axis, sec.radius)
    return box_residuals(points, sec.centre, sec.axis, sec.up, sec.width, sec.height)


def fit_sections(
    points: np.ndarray,
    path: Path3,
    section: str,
    slice_length: float,
    radius: float | None = None,
    width: float | None = None,
    height: float | None = None,
    up_hint: np.ndarray | None = None,
    free_radius: bool = False,
    margin: float = 0.25,
    min_points: int = 12,
) -> list[Section]:
    """Fit one section per slice of the path; each slice uses the points whose nearest
    path position falls in it (plus `margin` of a slice either side) and starts from its
    neighbour's fit, so the sections follow bends."""
    s_pts = path.project(points)
    lo = max(0.0, float(np.percentile(s_pts, 0.5)))
    hi = min(path.s[-1], float(np.percentile(s_pts, 99.5)))
    out: list[Section] = []
    prev_up = up_hint
    for s0, s1 in slice_ranges(hi, slice_length, lo):
        pad = margin * (s1 - s0)
        pick = (s_pts >= s0 - pad) & (s_pts < s1 + pad)
        if pick.sum() < min_points:
            continue
        pts = points[pick]
        mid = 0.5 * (s0 + s1)
        axis0 = out[-1].axis if out else path.tangent(mid)
        centre0 = (
            path.at(mid)
            if not out
            else out[-1].centre + axis0 * (mid - 0.5 * (out[-1].s0 + out[-1].s1))
        )
        sec, res = _fit_one(
            pts, section, centre0, axis0, prev_up, radius, width, height, free_radius, s0, s1
        )
        # Refit on the inliers: Huber alone still feels gross outliers.
        inl = np.abs(res) < 3 * robust_scale(res)
        if min_points <= inl.sum() < len(pts):
            sec, res = _fit_one(
                pts[inl],
                section,
                sec.centre,
                sec.axis,
                sec.up,
                sec.radius or radius,
                width,
                height,
                free_radius,
                s0,
                s1,
            )
            res = _residuals(points[pick], sec)
        inl = np.abs(res) < 3 * robust_scale(res)
        sec.rms = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float("nan")
        sec.n_points, sec.inliers = int(len(pts)), float(inl.mean())
        prev_up = sec.up
        out.append(sec)
    return out


def free_size_sections(
    points: np.ndarray,
    path: Path3,
    section: str,
    size: float,
    slice_sizes: float,
    min_points: int,
    aspect: float = 1.0,
) -> tuple[list[Section], np.ndarray]:
    """Sections `slice_sizes` sizes long fitted with a free size (starting from `size`),
    and each one's size: the diameter, or the larger side of a box. A box keeps its known
    shape, `aspect` (smaller side over larger), and only its scale is free: a square fit
    to a 30 × 20 mm duct sized it 21 mm, and the scale came out 43 % too large."""
    if section == "round":
        kwargs = {"radius": size / 2}
    else:
        kwargs = {"width": size, "height": size * aspect}
    found = fit_sections(
        points,
        path,
        section,
        slice_sizes * size,
        free_radius=True,
        min_points=min_points,
        **kwargs,
    )
    sizes = np.array(
        [2 * f.radius if section == "round" else max(f.width, f.height) for f in found]
    )
    return found, sizes
