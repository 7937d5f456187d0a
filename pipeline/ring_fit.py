"""Cross-sections from laser rings, as pure functions: robust circle and ellipse fits and
defects as departures from the fit (002: "a curve fitting procedure was used to fit each
ring"). Points are 2D, in metres, in a plane square to the pipe (or laser) axis.

Robustness: both fits are iteratively reweighted (Huber weights, the scale from the
median absolute deviation of the residuals), so a dent or a hole's lit rim covering a
small part of the ring hardly moves the fit. Ovality = (Dmax − Dmin) / Dmean of the
ellipse, Dmean = (Dmax + Dmin) / 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

HUBER_K = 1.345


@dataclass(frozen=True)
class Circle:
    centre: np.ndarray  # (2,)
    radius: float
    residuals: np.ndarray  # (N,) signed, positive outside
    rms: float

    @property
    def diameter(self) -> float:
        return 2 * self.radius


@dataclass(frozen=True)
class Ellipse:
    centre: np.ndarray  # (2,)
    a: float  # semi-major
    b: float  # semi-minor
    angle: float  # of the major axis from the first coordinate axis, radians
    residuals: np.ndarray  # (N,) radial from the centre, positive outside
    rms: float

    @property
    def ovality(self) -> float:
        return (self.a - self.b) / (0.5 * (self.a + self.b))

    def radius_at(self, psi: np.ndarray) -> np.ndarray:
        """The ellipse's distance from its centre in direction psi."""
        c, s = np.cos(psi - self.angle), np.sin(psi - self.angle)
        return self.a * self.b / np.sqrt((self.b * c) ** 2 + (self.a * s) ** 2)


def huber_weights(residuals: np.ndarray, floor: float = 1e-7) -> np.ndarray:
    scale = max(1.4826 * float(np.median(np.abs(residuals - np.median(residuals)))), floor)
    a = np.abs(residuals) / (HUBER_K * scale)
    return np.where(a <= 1, 1.0, 1.0 / np.maximum(a, 1e-12))


def _kasa(q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
    a = np.column_stack([q, np.ones(len(q))]) * w[:, None]
    rhs = (q**2).sum(1) * w
    sol = np.linalg.lstsq(a, rhs, rcond=None)[0]
    centre = sol[:2] / 2
    return centre, float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))


def fit_circle(q: np.ndarray, iterations: int = 15) -> Circle:
    """Robust geometric circle fit (Kasa start, Huber-weighted Gauss–Newton) to q (N, 2)."""
    q = np.asarray(q, float)
    if len(q) < 3:
        raise ValueError(f"a circle needs 3 points, got {len(q)}")
    mean = q.mean(0)
    p = q - mean
    centre, radius = _kasa(p, np.ones(len(p)))
    w = np.ones(len(p))
    for _ in range(iterations):
        d = p - centre
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-15)
        res = dist - radius
        w = huber_weights(res)
        jac = np.column_stack([-d[:, 0] / dist, -d[:, 1] / dist, -np.ones(len(p))])
        sw = np.sqrt(w)
        delta = np.linalg.lstsq(jac * sw[:, None], -res * sw, rcond=None)[0]
        centre, radius = centre + delta[:2], radius + delta[2]
        if np.abs(delta).max() < 1e-12 * max(radius, 1e-12):
            break
    d = p - centre
    res = np.hypot(d[:, 0], d[:, 1]) - radius
    return Circle(centre + mean, float(radius), res, _wrms(res, huber_weights(res)))


def _conic(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted direct least-squares ellipse (Fitzgibbon, in Halir & Flusser's stable
    form): conic coefficients (a, b, c, d, e, f) of a x² + b xy + c y² + d x + e y + f = 0."""
    x, y = q[:, 0], q[:, 1]
    sw = np.sqrt(w)[:, None]
    d1 = np.column_stack([x * x, x * y, y * y]) * sw
    d2 = np.column_stack([x, y, np.ones(len(x))]) * sw
    s1, s2, s3 = d1.T @ d1, d1.T @ d2, d2.T @ d2
    t = -np.linalg.solve(s3, s2.T)
    m = s1 + s2 @ t
    m = np.array([m[2] / 2, -m[1], m[0] / 2])
    vals, vecs = np.linalg.eig(m)
    vecs = np.real(vecs)
    cond = 4 * vecs[0] * vecs[2] - vecs[1] ** 2
    a1 = vecs[:, np.argmax(cond)]
    return np.concatenate([a1, t @ a1])


def _conic_to_ellipse(coef: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    a, b, c, d, e, f = coef
    den = b * b - 4 * a * c
    cx = (2 * c * d - b * e) / den
    cy = (2 * a * e - b * d) / den
    # Value of the conic at the centre, and the quadratic form's eigen-decomposition.
    f0 = a * cx * cx + b * cx * cy + c * cy * cy + d * cx + e * cy + f
    vals, vecs = np.linalg.eigh(np.array([[a, b / 2], [b / 2, c]]))
    axes = np.sqrt(-f0 / vals)
    major = int(np.argmax(axes))
    angle = math.atan2(vecs[1, major], vecs[0, major]) % math.pi
    return np.array([cx, cy]), float(axes.max()), float(axes.min()), angle


def fit_ellipse(q: np.ndarray, iterations: int = 10) -> Ellipse:
    """Robust ellipse fit to q (N, 2): the direct least-squares conic, reweighted by Huber
    weights of the radial residuals (the distance from the centre minus the ellipse's)."""
    q = np.asarray(q, float)
    if len(q) < 6:
        raise ValueError(f"an ellipse needs 6 points, got {len(q)}")
    mean = q.mean(0)
    scale = float(np.sqrt(((q - mean) ** 2).sum(1).mean())) or 1.0
    p = (q - mean) / scale
    w = np.ones(len(p))
    for _ in range(iterations):
        centre, a, b, angle = _conic_to_ellipse(_conic(p, w))
        ell = Ellipse(centre, a, b, angle, np.zeros(0), 0.0)
        d = p - centre
        res = np.hypot(d[:, 0], d[:, 1]) - ell.radius_at(np.arctan2(d[:, 1], d[:, 0]))
        w = huber_weights(res, 1e-9)
    res = res * scale
    return Ellipse(centre * scale + mean, a * scale, b * scale, angle, res, _wrms(res, w))


def _wrms(res: np.ndarray, w: np.ndarray) -> float:
    return float(np.sqrt(np.sum(w * res**2) / max(np.sum(w), 1e-12)))


def defects_along_ring(
    index: np.ndarray,
    points: np.ndarray,
    residuals: np.ndarray,
    n_angles: int,
    scanned: np.ndarray,
    threshold: float,
    min_samples: int = 2,
    centre: np.ndarray | None = None,
    radius: float | None = None,
) -> list[dict]:
    """Departures from the fit along one ring: circular runs of scan angles where the
    stripe is missing (scanned, but no point: a hole, a slot, a shadow) or departs from
    the fit by more than `threshold` (m; outward: a pit, groove or hole rim; inward: a
    dent or deposit), at least `min_samples` long.

    index (N,): each point's scan angle (0…n_angles−1); points (N, 3): where it lies;
    residuals (N,): its signed departure from the fit (positive outward). A run's extent
    along the ring is the chord between the normal points bounding it, times n/(n+1)
    for n samples (its edges lie halfway between samples) — for a run where the stripe
    is missing, the same over its missing samples only (the hole, without the lit rim or
    stray light beside it; the whole run's is `run_extent_m`); runs next to an unscanned
    angle, or filling the whole ring, have no bounds and are not reported. With the
    ring's fitted `centre` (3,) and `radius` the extents are arcs of that circle over
    the angle the bounding points subtend, as a defect's size around a pipe is given
    (a 30 mm slot around an 80 mm bore spans a 29.3 mm chord; the bounding points' own
    radii, on a rim, are the least certain); without, chords."""
    state = np.full(n_angles, 2, np.int8)  # 2 missing, 1 departs, 0 normal, -1 unscanned
    state[~np.asarray(scanned, bool)] = -1
    res_at = np.full(n_angles, np.nan)
    slot = np.full(n_angles, -1)
    state[index] = np.where(np.abs(residuals) > threshold, 1, 0)
    res_at[index], slot[index] = residuals, np.arange(len(index))
    normal = np.flatnonzero(state == 0)
    if len(normal) == 0:
        return []
    # Walk the circle from a normal sample so no run is split by the wrap.
    order = (np.arange(n_angles) + normal[0]) % n_angles
    s = state[order]
    flagged = s >= 1
    edges = np.flatnonzero(np.diff(flagged.astype(np.int8)))
    starts, ends = edges[::2] + 1, edges[1::2] + 1  # runs [start, end)
    out = []
    for a, b in zip(starts, ends, strict=False):
        n = b - a
        if n < min_samples or s[a - 1] != 0 or s[b % n_angles] != 0:
            continue
        run = order[a:b]
        p0, p1 = points[slot[order[a - 1]]], points[slot[order[b % n_angles]]]
        res = res_at[run]
        missing = int(np.sum(state[run] == 2))
        if missing * 2 >= n:
            kind = "missing"
        else:
            kind = "outward" if res[np.nanargmax(np.abs(res))] > 0 else "inward"
        present = run[state[run] == 1]
        extent = _span(p0, p1, centre, radius) * n / (n + 1)
        if kind == "missing":  # the hole itself: the span where the stripe is gone
            gone = np.flatnonzero(state[run] == 2)
            m = gone[-1] - gone[0] + 1
            q0 = points[slot[order[a + gone[0] - 1]]]
            q1 = points[slot[order[(a + gone[-1] + 1) % n_angles]]]
            extent_run, extent = extent, _span(q0, q1, centre, radius) * m / (m + 1)
        else:
            extent_run = extent
        out.append(
            {
                "kind": kind,
                "first_angle": int(run[0]),
                "last_angle": int(run[-1]),
                "samples": int(n),
                "missing_samples": missing,
                "extent_m": extent,
                "run_extent_m": extent_run,
                "max_departure_m": _largest(res_at[present]),
                "centre": (0.5 * (p0 + p1)).tolist(),
            }
        )
    return out


def _span(p0: np.ndarray, p1: np.ndarray, centre: np.ndarray | None, radius: float | None) -> float:
    """The chord p0–p1, or with a centre and radius the arc between them about it."""
    if centre is None or radius is None:
        return float(np.linalg.norm(p1 - p0))
    a, b = p0 - centre, p1 - centre
    return float(radius * math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


def _largest(values: np.ndarray) -> float | None:
    """The value of largest magnitude (signed), None for none."""
    return None if len(values) == 0 else float(values[np.argmax(np.abs(values))])
