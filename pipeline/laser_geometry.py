"""The math of a laser ring profiler (002), as pure functions: no file I/O.

- Rays: pixels → unit rays in the camera frame and back (COLMAP models; OPENCV_FISHEYE
  continued past 90° with θ = atan2(r, z), as the simulator's lenses; pycolmap is the
  reference inside 90°).
- Ring extraction: a radial line scan from an origin (002: lines from the origin to every
  point of the largest inscribed circle), all lines sampled at once with `cv2.remap`, and
  a sub-pixel peak of the red stripe on each line (see `extract_ring`).
- Triangulation: each stripe ray intersected with the laser cone (closed form; α = 180°
  is a ray–plane intersection).
- Calibration: stripe rays seen inside a reference pipe of known diameter, with known
  camera poses relative to it, intersected with the pipe's cylinder give points on the
  laser surface; the cone or plane is fitted to them (`calibrate_laser`).

Pixels are COLMAP's: (0, 0) is the top-left corner of the image, the centre of the
top-left pixel is (0.5, 0.5). The camera frame is OpenCV's (x right, y down, z forward).
The laser (formats.laser.Laser): apex = (offset_x, offset_y, baseline), axis =
R_y(yaw)·R_x(pitch)·z, each lit ray at α/2 from the axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from formats.laser import Laser

# --------------------------------------------------------------------------- camera rays


def _fisheye_distort(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
    t2 = theta * theta
    return theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def _fisheye_undistort(theta_d: np.ndarray, k: np.ndarray, iterations: int = 10) -> np.ndarray:
    theta = theta_d.copy()
    for _ in range(iterations):
        t2 = theta * theta
        f = _fisheye_distort(theta, k) - theta_d
        df = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
        theta = theta - f / df
    return theta


def pixel_rays(camera, pixels: np.ndarray) -> np.ndarray:
    """Unit rays (N, 3) in the camera frame through pixels (N, 2); NaN where none.

    OPENCV_FISHEYE is inverted here (Newton on θd(θ)), valid past 90° from the axis;
    other models go through pycolmap's `cam_ray_from_img`."""
    pixels = np.asarray(pixels, float).reshape(-1, 2)
    model = camera.model.name if hasattr(camera.model, "name") else str(camera.model)
    if model != "OPENCV_FISHEYE":
        rays = np.asarray(camera.cam_ray_from_img(pixels), float).reshape(-1, 3)
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)
    fx, fy, cx, cy, *k = np.asarray(camera.params, float)
    k = np.asarray(k)
    xd, yd = (pixels[:, 0] - cx) / fx, (pixels[:, 1] - cy) / fy
    theta_d = np.hypot(xd, yd)
    theta = _fisheye_undistort(theta_d, k)
    ok = (np.abs(_fisheye_distort(theta, k) - theta_d) < 1e-6) & (theta >= 0) & (theta <= math.pi)
    scale = np.where(theta_d > 1e-12, np.sin(theta) / np.maximum(theta_d, 1e-12), 1.0)
    rays = np.stack([xd * scale, yd * scale, np.cos(theta)], 1)
    rays[~ok] = np.nan
    return rays


def project_points(camera, points: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) → pixels (N, 2); OPENCV_FISHEYE with θ = atan2(r, z)."""
    points = np.asarray(points, float).reshape(-1, 3)
    model = camera.model.name if hasattr(camera.model, "name") else str(camera.model)
    if model != "OPENCV_FISHEYE":
        return np.asarray(camera.img_from_cam(points), float).reshape(-1, 2)
    fx, fy, cx, cy, *k = np.asarray(camera.params, float)
    r = np.hypot(points[:, 0], points[:, 1])
    theta = np.arctan2(r, points[:, 2])
    scale = np.where(r > 1e-15, _fisheye_distort(theta, np.asarray(k)) / np.maximum(r, 1e-15), 0)
    return np.stack([fx * points[:, 0] * scale + cx, fy * points[:, 1] * scale + cy], 1)


# --------------------------------------------------------------------------- laser surface


def laser_axis(pitch: float, yaw: float) -> np.ndarray:
    """R_y(yaw)·R_x(pitch)·(0, 0, 1), angles in radians (formats.laser's convention)."""
    return np.array(
        [math.cos(pitch) * math.sin(yaw), -math.sin(pitch), math.cos(pitch) * math.cos(yaw)]
    )


def axis_angles(axis: np.ndarray) -> tuple[float, float]:
    """(pitch, yaw) in radians of a unit axis (the inverse of `laser_axis`)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    pitch = math.asin(float(np.clip(-a[1], -1, 1)))
    return pitch, math.atan2(float(a[0]), float(a[2]))


def plane_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors square to `axis` and to each other: e1 near camera x (right),
    e2 = axis × e1 near camera y (down), so azimuth ψ = atan2(e2, e1) turns like the
    image's scan angle."""
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - n * (ref @ n)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def intersect_cone(
    rays: np.ndarray, apex: np.ndarray, axis: np.ndarray, half_angle: float
) -> np.ndarray:
    """Distances t ≥ 0 along rays from the camera centre (N, 3 unit) to the laser surface
    {X : angle(X − apex, axis) = half_angle} (one nappe); NaN where a ray misses it.

    Closed form: (t d − A)·n = |t d − A| cos β squares to a quadratic in t; a root
    counts where (t d − A)·n has the sign of cos β. β = 90° (a plane) is t = A·n / d·n."""
    d = np.asarray(rays, float).reshape(-1, 3)
    a = np.asarray(apex, float)
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    cb = math.cos(half_angle)
    dn, an = d @ n, float(a @ n)
    with np.errstate(divide="ignore", invalid="ignore"):
        if abs(cb) < 1e-9:
            t = an / dn
            return np.where(np.isfinite(t) & (t > 0), t, np.nan)
        c2 = cb * cb
        qa = dn * dn - c2
        qb = -2 * (dn * an - c2 * (d @ a))
        qc = an * an - c2 * float(a @ a)
        disc = qb * qb - 4 * qa * qc
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        roots = np.stack([(-qb - sq) / (2 * qa), (-qb + sq) / (2 * qa)], 1)
        lin = np.abs(qa) < 1e-12  # a ray parallel to the cone's surface: one root
        roots[lin] = np.stack([-qc / qb[lin], np.full(lin.sum(), np.nan)], 1)
        side = (roots * dn[:, None] - an) * np.sign(cb)
        good = np.isfinite(roots) & (roots > 0) & (side > 0)
        roots = np.where(good, roots, np.inf)
        t = roots.min(1)
    return np.where(np.isfinite(t), t, np.nan)


def triangulate(camera, laser: Laser, pixels: np.ndarray) -> np.ndarray:
    """Stripe pixels (N, 2) → camera-frame points (N, 3) on the laser surface; NaN rows
    where the ray misses it."""
    rays = pixel_rays(camera, pixels)
    t = intersect_cone(rays, laser.apex, laser.axis, laser.half_angle)
    return rays * t[:, None]


def laser_ring(laser: Laser, radius: float, n: int = 720) -> np.ndarray:
    """Points (n, 3) of the laser surface at `radius` from its axis, around the axis."""
    e1, e2 = plane_basis(laser.axis)
    psi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    beta = laser.half_angle
    along = radius / math.tan(beta) if abs(math.cos(beta)) > 1e-9 else 0.0
    ring = np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2
    return laser.apex + along * laser.axis + radius * ring


# --------------------------------------------------------------------------- radial scan


@dataclass(frozen=True)
class RadialScan:
    """K radial lines from `origin` (COLMAP pixels), each sampled at `radii` (R,).

    `map_x`, `map_y` (K, R) are the sample positions in OpenCV's pixel convention (the
    centre of the top-left pixel at 0, 0) for `cv2.remap`; `band` (K, R) marks the samples
    where the stripe may lie (the expected range band), and `scanned` (K,) the lines whose
    band lies inside the image."""

    origin: np.ndarray
    phi: np.ndarray
    radii: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray
    band: np.ndarray
    scanned: np.ndarray

    @property
    def step(self) -> float:
        return float(self.radii[1] - self.radii[0])

    def pixels(self, radius: np.ndarray) -> np.ndarray:
        """(K, 2) COLMAP pixels at a radius (K,) along each line (NaN stays NaN)."""
        return self.origin + radius[:, None] * np.stack([np.cos(self.phi), np.sin(self.phi)], 1)


def inscribed_radius(width: int, height: int, origin: np.ndarray) -> float:
    """Radius of the largest circle about `origin` inside the image (002's circle A)."""
    ox, oy = origin
    return float(min(ox, oy, width - ox, height - oy))


def radial_scan(
    width: int,
    height: int,
    origin: np.ndarray,
    n_angles: int,
    step: float = 0.5,
    r_min: float = 2.0,
    r_max: float | None = None,
    band: np.ndarray | None = None,
) -> RadialScan:
    """The scan lines; `band` (K, 2): per line the radii (px) the stripe may lie between
    (None: the whole line). Samples past r_max (default: the inscribed circle) are not
    taken; lines whose band is cut by r_max are not `scanned`."""
    origin = np.asarray(origin, float)
    r_max = inscribed_radius(width, height, origin) if r_max is None else float(r_max)
    phi = np.arange(n_angles) * (2 * np.pi / n_angles)
    if band is None:
        band = np.tile([r_min, r_max], (n_angles, 1))
    band = np.asarray(band, float)
    lo = max(r_min, float(np.nanmin(band[:, 0])))
    hi = min(r_max, float(np.nanmax(band[:, 1])))
    radii = np.arange(lo, max(hi, lo + 4 * step) + step / 2, step)
    x = origin[0] + np.cos(phi)[:, None] * radii - 0.5
    y = origin[1] + np.sin(phi)[:, None] * radii - 0.5
    inside = (radii[None] >= band[:, :1]) & (radii[None] <= band[:, 1:]) & (radii[None] <= r_max)
    scanned = np.isfinite(band).all(1) & (band[:, 1] <= r_max + 1e-9)
    return RadialScan(
        origin, phi, radii, x.astype(np.float32), y.astype(np.float32), inside, scanned
    )


def expected_band(
    camera,
    laser: Laser,
    origin: np.ndarray,
    phi: np.ndarray,
    radius_range: tuple[float, float],
    margin_px: float = 3.0,
) -> np.ndarray:
    """Per scan angle (K,) the image radii (K, 2) about `origin` where the stripe of a
    wall between radius_range[0] and radius_range[1] from the laser axis projects; NaN
    where that part of the laser surface is not in front of the lens."""
    out = []
    for radius in radius_range:
        pix = project_points(camera, laser_ring(laser, radius, 2048))
        d = pix - origin
        ang = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi)
        r = np.hypot(d[:, 0], d[:, 1])
        order = np.argsort(ang)
        ang, r = ang[order], r[order]
        ang = np.concatenate([ang[-1:] - 2 * np.pi, ang, ang[:1] + 2 * np.pi])
        r = np.concatenate([r[-1:], r, r[:1]])
        out.append(np.interp(phi, ang, r))
    a, b = out
    band = np.stack([np.minimum(a, b) - margin_px, np.maximum(a, b) + margin_px], 1)
    return band


# --------------------------------------------------------------------------- extraction


@dataclass(frozen=True)
class RingConf:
    """Ring extraction settings (pixels are image pixels).

    weights: contrast = weights · (R, G, B) (default red minus the mean of green and
    blue: the red stripe against a white-LED-lit wall); min_contrast: least peak height
    above the local background (grey levels); relative: a peak must reach this share of
    the line's strongest one to be a candidate; window_px: half width of the peak window
    (background, half-maximum crossings); max_width_px: widest accepted stripe (full width
    at half maximum along the line); gate_px: largest departure of a line's peak from
    the running median of its neighbours (`neighbours` lines either side);
    smooth_lines: the radius is averaged over this many lines either side, those within
    `smooth_px` of it (a profile filter along the ring: ±7 of 1440 lines is ±1.2 mm of an
    80 mm bore; a step deeper than smooth_px is kept, a gap's edge averages over the
    lines it has; stainless-80mm GOM sigma 0.060 → 0.048 mm from ±2 to ±7); vote_ratio,
    vote_lines: a line's first pick votes for the continuity reference only if its
    prominence reaches vote_ratio × the median prominence of the picks within
    ±vote_lines (dim stray light does not steer the reference; see extract_ring);
    blur_px: σ of the Gaussian the stripe is re-centred on (`smooth_centres`, Steger's
    line detector): the red-minus-grey contrast is all chroma, which H.264's 4:2:0
    carries at half resolution, and a stripe a pixel or two wide sampled between pixels
    locks its centre to the grid, the same bias on a line in every frame; smoothed it is
    band-limited (stainless-80mm single lines 0.20 → 0.06 px median against the truth;
    0: none), keeping the sharp centres' median offset over ±bias_lines (on oval-150mm's
    obliquely seen stripe smoothing alone moved the centres 0.35 px inward); edge_ratio:
    a gap (hole, slot) is widened over the lines next to it whose stripe is below
    edge_ratio × its height just beyond, on that side (`trim_gap_edges`; 0: none).
    """

    weights: tuple[float, float, float] = (1.0, -0.5, -0.5)
    min_contrast: float = 12.0
    relative: float = 0.35
    window_px: float = 5.0
    max_width_px: float = 8.0
    gate_px: float = 2.5
    neighbours: int = 6
    smooth_lines: int = 7
    smooth_px: float = 1.0
    vote_ratio: float = 0.5
    vote_lines: int = 90
    blur_px: float = 1.5
    bias_lines: int = 15
    edge_ratio: float = 0.3


def contrast_image(image: np.ndarray, weights: tuple[float, float, float]) -> np.ndarray:
    """weights · RGB as float32 (H, W)."""
    m = np.asarray([weights], np.float32)
    return cv2.transform(np.ascontiguousarray(image).astype(np.float32), m)


def smoothed(contrast: np.ndarray, sigma_px: float) -> np.ndarray:
    """The contrast image under a Gaussian of σ sigma_px (cut at ±2.5 σ: a third of
    OpenCV's default ±4 σ kernel's cost)."""
    k = 2 * math.ceil(2.5 * sigma_px) + 1
    return cv2.GaussianBlur(contrast, (k, k), sigma_px, borderType=cv2.BORDER_REPLICATE)


def sample_lines(contrast: np.ndarray, scan: RadialScan) -> np.ndarray:
    """The contrast along every scan line (K, R), bilinear; outside the image is 0."""
    return cv2.remap(
        contrast, scan.map_x, scan.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )


def circular_running_median(values: np.ndarray, half: int) -> np.ndarray:
    """NaN-aware median over ±half neighbours, wrapping around the circle (NaN where a
    window holds no number)."""
    if half <= 0:
        return values.copy()
    windows = np.sort(circular_windows(values, half), axis=1)
    n = np.isfinite(windows).sum(1)  # NaNs sort last
    lo = np.clip((n - 1) // 2, 0, None)
    hi = np.clip(n // 2, 0, None)
    rows = np.arange(len(values))
    med = 0.5 * (windows[rows, lo] + windows[rows, hi])
    return np.where(n > 0, med, np.nan)


def coarse_running_median(values: np.ndarray, half: int, samples: int = 15) -> np.ndarray:
    """circular_running_median over ±half, taken on every k-th value (about `samples`
    each side) and held over the k values around it: a wide window at a tenth of the
    cost (n must be a multiple of k, else the full median)."""
    k = max(1, half // samples)
    n = len(values)
    if k == 1 or n % k:
        return circular_running_median(values, half)
    coarse = circular_running_median(values[k // 2 :: k], max(1, half // k))
    return np.repeat(coarse, k)


def _take(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    return np.take_along_axis(a, idx, axis=1)


def subpixel_peaks(
    lines: np.ndarray, index: np.ndarray, half: int, max_width: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel peak positions (in samples) near `index` (K,) on each line (K, R).

    The peak is the midpoint of the two half-maximum crossings (linear interpolation)
    around the window's maximum, over the background (the lower of the minima either side
    in ±`half` samples). For a symmetric stripe this is its centre at any level, so a
    flat-topped (saturated) peak gives the plateau's centre. Returns position, height
    above background and width (samples); NaN position where the peak has no crossing on
    a side within the window or is wider than `max_width` samples."""
    k, r = lines.shape
    offs = np.arange(-half, half + 1)
    cols = np.clip(index[:, None] + offs, 0, r - 1)
    win = _take(lines, cols)
    # The window's maximum near the candidate (a noisy flank may hold the first local max).
    q = max(1, half // 2)
    centre = win[:, half - q : half + q + 1]
    shift = np.argmax(centre, 1) - q
    cols = np.clip(index[:, None] + shift[:, None] + offs, 0, r - 1)
    win = _take(lines, cols)
    peak = win[:, half]
    background = np.maximum(win[:, :half].min(1), win[:, half + 1 :].min(1))
    height = peak - background
    level = background + 0.5 * height
    below = win < level[:, None]
    left_part = below[:, half - 1 :: -1]  # from the peak going left
    right_part = below[:, half + 1 :]
    has_l, has_r = left_part.any(1), right_part.any(1)
    il = half - 1 - np.argmax(left_part, 1)  # first sample below, left of the peak
    ir = half + 1 + np.argmax(right_part, 1)
    rows = np.arange(k)
    wl0, wl1 = win[rows, il], win[rows, np.minimum(il + 1, 2 * half)]
    wr0, wr1 = win[rows, ir], win[rows, np.maximum(ir - 1, 0)]
    with np.errstate(divide="ignore", invalid="ignore"):
        xl = il + (level - wl0) / (wl1 - wl0)
        xr = ir - (level - wr0) / (wr1 - wr0)
    width = xr - xl
    pos = index + shift - half + 0.5 * (xl + xr)
    ok = has_l & has_r & (width <= max_width) & np.isfinite(pos)
    return np.where(ok, pos, np.nan), height, np.where(ok, width, np.nan)


def extract_ring(image: np.ndarray, scan: RadialScan, conf: RingConf = RingConf()) -> np.ndarray:
    """The stripe's radius (K,) along each scan line in image pixels, NaN where none.

    On each line, candidates are local maxima of the contrast inside the expected band
    whose prominence over the local background (minimum within ±window) is at least
    `min_contrast` and `relative` × the line's strongest. Ghosts (the stripe mirrored by
    a glossy wall) are rejected three ways: (1) the band from the nominal geometry and
    pipe size excludes most; (2) of the candidates the innermost is taken first — for a
    forward-looking lens a ghost is always farther out than the stripe it mirrors,
    because a ray reflected by a pipe wall keeps its speed along the pipe, so the wall
    point it first meets is nearer the lens than the lit point; (3) continuity: the
    running median of the neighbouring lines' picks is the reference, every line then
    takes its candidate nearest that reference if within `gate_px`, else none. Only picks
    as bright as `vote_ratio` × their surroundings' vote: inside a hole the innermost
    candidate is light on the hole's far bore face (seen through the hole, nearer the
    image centre than the stripe and a third as bright), which otherwise pulled the
    reference off the wall and lost the stripe for 0.6 mm before each rim (a 3 mm hole
    measured 4.2 mm on stainless-80mm). Then gaps are widened to where the stripe fades
    (`trim_gap_edges`), the centres taken on the smoothed contrast (`smooth_centres`) and
    averaged along the ring (`circular_close_mean`).
    Saturation: the half-maximum midpoint gives a plateau's centre (`subpixel_peaks`)."""
    contrast = contrast_image(image, conf.weights)
    lines = sample_lines(contrast, scan)
    step = scan.step
    half = max(2, int(round(conf.window_px / step)))
    kernel = np.ones((1, 2 * half + 1), np.uint8)
    floor = cv2.erode(lines, kernel, borderType=cv2.BORDER_REPLICATE)
    banded = lines.copy()
    banded[~scan.band] = -1e6  # outside the band: never a candidate
    prominence = banded - floor
    mid = banded[:, 1:-1]
    local = np.zeros_like(scan.band)
    local[:, 1:-1] = (mid > banded[:, :-2]) & (mid >= banded[:, 2:])
    thr = np.maximum(conf.min_contrast, conf.relative * prominence.max(1))
    cand = local & (prominence >= thr[:, None])
    has = cand.any(1)
    radii = scan.radii.astype(np.float32)
    first = np.argmax(cand, 1)
    r_first = np.where(has, radii[first], np.nan)
    strength = np.where(has, prominence[np.arange(len(first)), first], np.nan)
    level = coarse_running_median(strength, conf.vote_lines)
    votes = np.where(strength >= conf.vote_ratio * level, r_first, np.nan)
    reference = circular_running_median(votes, conf.neighbours).astype(np.float32)
    dist = np.abs(radii[None] - reference[:, None])
    dist[~cand] = np.inf
    nearest = np.argmin(dist, 1)
    ok = dist[np.arange(len(nearest)), nearest] <= conf.gate_px  # False for NaN reference
    pos, height, _ = subpixel_peaks(lines, nearest, half, conf.max_width_px / step)
    radius = np.where(ok, scan.radii[0] + pos * step, np.nan)
    # Final continuity check on the refined radii.
    smooth = circular_running_median(radius, conf.neighbours)
    radius = np.where(np.abs(radius - smooth) <= conf.gate_px, radius, np.nan)
    if conf.edge_ratio > 0:
        radius = trim_gap_edges(radius, height, conf.edge_ratio)
    if conf.blur_px > 0:
        radius = smooth_centres(contrast, scan, nearest, radius, conf)
    return circular_close_mean(radius, conf.smooth_lines, conf.smooth_px)


def smooth_centres(
    contrast: np.ndarray, scan: RadialScan, index: np.ndarray, radius: np.ndarray, conf: RingConf
) -> np.ndarray:
    """The stripe's radius on the lines it was found on (`radius`, NaN: none), re-centred
    on the contrast smoothed by blur_px (Steger) plus the local median of the sharp
    centres' offset from those (±bias_lines), except within the smoothing's reach of
    a gap, where the smoothed stripe leans away from the missing light and the sharp
    centre is kept. Lines whose smoothed stripe is fainter than min_contrast (a speck of
    stray light, sharp but small) are dropped."""
    step = scan.step
    half = max(2, int(round(conf.window_px / step)))
    lines = sample_lines(smoothed(contrast, conf.blur_px), scan)
    wide = conf.max_width_px + 2.4 * conf.blur_px
    pos, height, _ = subpixel_peaks(lines, index, half, wide / step)
    fine = scan.radii[0] + pos * step
    # Smoothing moves the centre of a lopsided stripe (a wall seen obliquely stretches
    # one flank; a blurred ring also peaks inside itself): the sharp centres' local median
    # offset is put back, so only their line-to-line scatter is taken out.
    fine = fine + circular_running_median(radius - fine, min(conf.bias_lines, len(radius) // 3))
    gap = ~np.isfinite(radius)
    reach = 2.5 * conf.blur_px  # px along the ring
    ring_px = np.nanmedian(radius) * (2 * np.pi / len(radius)) if (~gap).any() else 1.0
    lines_reach = int(np.ceil(reach / max(ring_px, 1e-6)))
    near = circular_windows(gap, lines_reach).any(1)
    out = np.where(near | ~np.isfinite(fine), radius, fine)
    out = np.where(np.isfinite(height) & (height < conf.min_contrast), np.nan, out)
    return np.where(gap, np.nan, out)


def trim_gap_edges(
    radius: np.ndarray, height: np.ndarray, ratio: float, near: int = 6, far: int = 18
) -> np.ndarray:
    """Widen every gap of `radius` (NaN runs, wrapping) over the neighbouring lines whose
    stripe is lower than `ratio` × its height just beyond that side of the gap (the
    median `height` of the found lines `near`…`far` lines out): the stripe fades into a
    hole over a few lines (the lens, the pixel filter and the video's half-resolution
    chroma blur its end), and a line that grazes the edge still sees part of it.

    The reference is each side's own: the stripe's height changes along the ring (the
    wall's texture, the LEDs), and against the ring's median the threshold crossing
    moved with it. On stainless-80mm's eight holes and slots the crossing of 0.3 × the
    local height lies +0.01 lines (σ 0.8) from the true rim, against 0.2 × the ring's
    median +0.10 (σ 23, with runs lost into neighbouring gaps) and 0.5 × local −1.3."""
    gap = ~np.isfinite(radius)
    n = len(radius)
    if not gap.any() or gap.all() or ratio <= 0:
        return radius
    h = np.where(gap, np.nan, height)
    out = gap.copy()
    start = np.flatnonzero(gap & ~np.roll(gap, 1))  # first line of each run
    end = np.flatnonzero(gap & ~np.roll(gap, -1))  # last line of each run
    for a, b in zip(start, np.roll(end, -1) if end[0] < start[0] else end, strict=True):
        for edge, step in ((a, -1), (b, 1)):
            beyond = h[(edge + step * np.arange(near, far)) % n]
            beyond = beyond[np.isfinite(beyond)]
            if len(beyond) == 0:
                continue
            floor = ratio * float(np.median(beyond))
            i = (edge + step) % n
            while not out[i] and np.isfinite(h[i]) and h[i] < floor:
                out[i] = True
                i = (i + step) % n
    return np.where(out, np.nan, radius)


def circular_windows(values: np.ndarray, half: int) -> np.ndarray:
    """(n, 2 half + 1) view: each value's ±half neighbours, wrapping around the circle."""
    padded = np.concatenate([values[len(values) - half :], values, values[:half]])
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)


def circular_close_mean(values: np.ndarray, half: int, within: float) -> np.ndarray:
    """Mean of each value with those of its ±half neighbours (wrapping) that lie within
    `within` of it; NaN stays NaN."""
    windows = circular_windows(values, half)
    with np.errstate(invalid="ignore"):
        close = np.abs(windows - values[:, None]) <= within  # False for NaN either side
    count = close.sum(1)
    total = np.where(close, windows, 0.0).sum(1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


# --------------------------------------------------------------------------- calibration


def intersect_cylinder(origins: np.ndarray, rays: np.ndarray, radius: float) -> np.ndarray:
    """Distances t > 0 (N,) from origins (N, 3) along unit rays (N, 3) to the cylinder
    x² + y² = radius² (axis z); the exit from inside (the larger root); NaN where none."""
    o, d = np.asarray(origins, float), np.asarray(rays, float)
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - radius**2
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b + np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)
    return np.where(t > 0, t, np.nan)


def stripe_points_in_pipe(
    camera, pixels: np.ndarray, pipe_from_cam: np.ndarray, radius: float
) -> np.ndarray:
    """Stripe pixels (N, 2) of one frame seen inside a reference pipe (axis z of the pipe
    frame, `radius`) with the camera at `pipe_from_cam` (4 × 4) → camera-frame points
    (N, 3) on the laser surface (where each ray meets the pipe wall)."""
    rays = pixel_rays(camera, pixels)
    rot, centre = pipe_from_cam[:3, :3], pipe_from_cam[:3, 3]
    d = rays @ rot.T
    t = intersect_cylinder(np.broadcast_to(centre, d.shape), d, radius)
    return rays * t[:, None]


@dataclass(frozen=True)
class Calibration:
    laser: Laser
    rms_m: float  # of the points' distances to the fitted surface
    points: int
    fitted: tuple[str, ...]  # which parameters were fitted


def cone_residuals(points: np.ndarray, apex: np.ndarray, axis: np.ndarray, half: float):
    """Signed distances of points to the cone surface (positive outside, away from axis)."""
    w = points - apex
    n = axis / np.linalg.norm(axis)
    along = w @ n
    across = np.linalg.norm(w - along[:, None] * n, axis=1)
    # Distance from a point to the line through the apex at angle β in its half-plane.
    return across * math.cos(half) - along * math.sin(half)


def calibrate_laser(
    points: np.ndarray,
    nominal: Laser,
    fit_opening_angle: bool = False,
    loss_scale_m: float = 1e-4,
) -> Calibration:
    """The laser fitted to points (N, 3, camera frame) on its surface.

    A plane (α = 180°, fit_opening_angle False) leaves the apex free within the plane, so
    the offsets stay nominal and pitch, yaw and baseline are fitted (total least squares,
    then a robust refinement); a cone fits offsets, baseline, pitch, yaw and (with
    `fit_opening_angle`) α by robust least squares (scipy, soft-L1 loss of scale
    `loss_scale_m`), from the nominal values."""
    from scipy.optimize import least_squares

    pts = np.asarray(points, float)
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) < 10:
        raise ValueError(f"only {len(pts)} calibration points (needs 10)")
    ox, oy = nominal.offset_m
    is_plane = abs(nominal.opening_angle_deg - 180.0) < 1e-9 and not fit_opening_angle
    if is_plane:
        # Plane n·X = d through the points (SVD), then robust refinement.
        mean = pts.mean(0)
        _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
        n = vt[2] * np.sign(vt[2][2] or 1.0)
        p0, y0 = axis_angles(n)

        def res(x):
            nn = laser_axis(x[0], x[1])
            apex = np.array([ox, oy, x[2]])
            return (pts - apex) @ nn

        b0 = float((mean @ n - n[0] * ox - n[1] * oy) / n[2])
        sol = least_squares(res, [p0, y0, b0], loss="soft_l1", f_scale=loss_scale_m)
        pitch, yaw, base = sol.x
        laser = _replace(nominal, base, pitch, yaw, (ox, oy), nominal.opening_angle_deg)
        return Calibration(laser, _rms(sol.fun), len(pts), ("baseline", "pitch", "yaw"))

    def res(x):
        apex = np.array([x[0], x[1], x[2]])
        half = x[5] / 2 if fit_opening_angle else nominal.half_angle
        return cone_residuals(pts, apex, laser_axis(x[3], x[4]), half)

    x0 = [
        ox,
        oy,
        nominal.baseline_m,
        math.radians(nominal.pitch_deg),
        math.radians(nominal.yaw_deg),
        math.radians(nominal.opening_angle_deg),
    ]
    sol = least_squares(res, x0, loss="soft_l1", f_scale=loss_scale_m, x_scale="jac")
    x = sol.x
    alpha = math.degrees(x[5]) if fit_opening_angle else nominal.opening_angle_deg
    laser = _replace(nominal, x[2], x[3], x[4], (x[0], x[1]), alpha)
    fitted = ("offset_x", "offset_y", "baseline", "pitch", "yaw")
    return Calibration(
        laser,
        _rms(sol.fun),
        len(pts),
        fitted + (("opening_angle",) if fit_opening_angle else ()),
    )


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v))))


def _replace(
    nominal: Laser, baseline: float, pitch: float, yaw: float, offset, alpha: float
) -> Laser:
    from dataclasses import replace

    return replace(
        nominal,
        baseline_m=float(baseline),
        pitch_deg=math.degrees(pitch),
        yaw_deg=math.degrees(yaw),
        offset_m=(float(offset[0]), float(offset[1])),
        opening_angle_deg=float(alpha),
    )


def scan_for(
    camera,
    laser: Laser,
    wall_radius: float,
    n_angles: int,
    step: float,
    radius_range: tuple[float, float],
    margin_px: float,
    origin: np.ndarray | None = None,
) -> RadialScan:
    """The radial scan for a probe: lines from `origin` (default the principal point) to
    the largest inscribed circle, the stripe expected where the nominal laser meets a wall
    between radius_range × wall_radius from its axis (±margin_px)."""
    if origin is None:
        origin = np.array([camera.principal_point_x, camera.principal_point_y], float)
    origin = np.asarray(origin, float)
    phi = np.arange(n_angles) * (2 * np.pi / n_angles)
    lo, hi = radius_range
    band = expected_band(
        camera, laser, origin, phi, (lo * wall_radius, hi * wall_radius), margin_px
    )
    return radial_scan(camera.width, camera.height, origin, n_angles, step, band=band)
