"""Classic structure from motion with OpenCV and NumPy (003), as pure functions.

SIFT features; FLANN k-d tree matching (k = 2) with Lowe's ratio test (0.65 in 003); a
RANSAC fundamental matrix as the geometric check of every pair; for the initial pair the
essential matrix (`findEssentialMat`) and `recoverPose`; further frames registered by
PnP RANSAC on their 2D-3D matches; `triangulatePoints` with reprojection, triangulation
angle and cheirality filters; and a bundle adjustment over poses and points with SciPy's
sparse least squares (Huber loss). Without the adjustment this is 003 as it was.

Everything here works in the pixel coordinates of a pinhole camera `K` (OpenCV's
convention: the centre of the top-left pixel is (0, 0)); fisheye frames are undistorted
to a pinhole view first (`fisheye_pinhole_maps`). Poses are cam_from_world (R, t).
No file is read or written here: the stage `classic_sfm` does that.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- features


@dataclass(frozen=True)
class Features:
    """Keypoints (N, 2) in pixels and their SIFT descriptors (N, 128), float32."""

    xy: np.ndarray
    desc: np.ndarray


def detect_sift(
    gray: np.ndarray,
    max_features: int = 4096,
    contrast_threshold: float = 0.02,
    mask: np.ndarray | None = None,
) -> Features:
    """SIFT keypoints and descriptors of an 8-bit grey image (the strongest `max_features`)."""
    sift = cv2.SIFT_create(nfeatures=max_features, contrastThreshold=contrast_threshold)
    kps, desc = sift.detectAndCompute(gray, mask)
    if desc is None or not kps:
        return Features(np.zeros((0, 2)), np.zeros((0, 128), np.float32))
    xy = np.array([k.pt for k in kps], dtype=np.float64)
    return Features(xy, desc.astype(np.float32))


def match_ratio(
    desc1: np.ndarray, desc2: np.ndarray, ratio: float = 0.65, trees: int = 5, checks: int = 64
) -> np.ndarray:
    """Index pairs (M, 2) of descriptors that pass Lowe's ratio test under a FLANN k-d
    tree search for the k = 2 nearest neighbours; where several descriptors of the first
    set pick one of the second, only the closest is kept (matches are one to one)."""
    if len(desc1) < 2 or len(desc2) < 2:
        return np.zeros((0, 2), int)
    cv2.setRNGSeed(0)  # the k-d trees are randomised: the same matches every run
    flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": trees}, {"checks": checks})
    knn = flann.knnMatch(desc1, desc2, k=2)
    best: dict[int, tuple[float, int]] = {}
    for pair in knn:
        if len(pair) < 2:
            continue
        m, n = pair
        closest = m.trainIdx not in best or m.distance < best[m.trainIdx][0]
        if m.distance < ratio * n.distance and closest:
            best[m.trainIdx] = (m.distance, m.queryIdx)
    out = np.array([(q, t) for t, (_, q) in best.items()], dtype=int).reshape(-1, 2)
    return out[np.argsort(out[:, 0])] if len(out) else out


# ------------------------------------------------------------------------ two views


def fundamental_inliers(
    x1: np.ndarray, x2: np.ndarray, threshold_px: float = 1.0, confidence: float = 0.999
) -> tuple[np.ndarray | None, np.ndarray]:
    """RANSAC fundamental matrix of corresponding pixels; (F or None, inlier mask)."""
    if len(x1) < 8:
        return None, np.zeros(len(x1), bool)
    cv2.setRNGSeed(0)
    F, mask = cv2.findFundamentalMat(x1, x2, cv2.FM_RANSAC, threshold_px, confidence, maxIters=5000)
    if F is None or F.shape != (3, 3):
        return None, np.zeros(len(x1), bool)
    return F, mask.ravel().astype(bool)


def relative_pose(
    x1: np.ndarray, x2: np.ndarray, K: np.ndarray, threshold_px: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """cam2_from_cam1 (R, t with |t| = 1) by `findEssentialMat` (RANSAC) and
    `recoverPose` (cheirality); with the mask of the points that pass both."""
    if len(x1) < 5:
        return None
    cv2.setRNGSeed(0)
    E, mask = cv2.findEssentialMat(x1, x2, K, cv2.RANSAC, 0.999, threshold_px)
    if E is None or E.shape != (3, 3):
        return None
    n, R, t, pose_mask = cv2.recoverPose(E, x1, x2, K, mask=mask.copy())
    if n < 5:
        return None
    return R, t.ravel(), pose_mask.ravel() > 0


# ------------------------------------------------------------------- triangulation


def projection(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return K @ np.c_[R, np.asarray(t).reshape(3, 1)]


def project(K: np.ndarray, R: np.ndarray, t: np.ndarray, X: np.ndarray):
    """Pixels (N, 2) and depths (N,) of world points in a camera."""
    Xc = X @ R.T + np.asarray(t).reshape(1, 3)
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = Xc[:, :2] / z[:, None]
    return uv @ K[:2, :2].T + K[:2, 2], z


def centre(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return -R.T @ np.asarray(t).reshape(3)


def triangulation_angles(c1: np.ndarray, c2: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Angle (rad) at each point between the rays to two camera centres."""
    a = c1[None] - X
    b = c2[None] - X
    cos = np.sum(a * b, 1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-300)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def triangulate(
    K: np.ndarray,
    pose1: tuple[np.ndarray, np.ndarray],
    pose2: tuple[np.ndarray, np.ndarray],
    x1: np.ndarray,
    x2: np.ndarray,
    max_reproj_px: float = 2.0,
    min_angle_deg: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """`triangulatePoints` of corresponding pixels in two posed views; the points (N, 3)
    and the mask of those in front of both cameras, reprojecting within `max_reproj_px`
    in both and seen under at least `min_angle_deg`."""
    if len(x1) == 0:
        return np.zeros((0, 3)), np.zeros(0, bool)
    Xh = cv2.triangulatePoints(
        projection(K, *pose1), projection(K, *pose2), x1.T.astype(np.float64), x2.T
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        X = (Xh[:3] / Xh[3]).T
    ok = np.isfinite(X).all(1)
    X[~ok] = 0.0
    for (R, t), x in ((pose1, x1), (pose2, x2)):
        uv, z = project(K, R, t, X)
        ok &= z > 0
        ok &= np.linalg.norm(uv - x, axis=1) <= max_reproj_px
    ang = triangulation_angles(centre(*pose1), centre(*pose2), X)
    ok &= ang >= math.radians(min_angle_deg)
    return X, ok


# ------------------------------------------------------------------------------ PnP


def register_pnp(
    X: np.ndarray,
    x: np.ndarray,
    K: np.ndarray,
    threshold_px: float = 2.0,
    min_inliers: int = 15,
    iterations: int = 2000,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """cam_from_world (R, t) of a view from 2D-3D matches by `solvePnPRansac`, refined on
    the inliers (Levenberg-Marquardt); with the inlier mask, or None below `min_inliers`."""
    if len(X) < max(6, min_inliers):
        return None
    ok, rvec, tvec, idx = cv2.solvePnPRansac(
        X.astype(np.float64),
        x.astype(np.float64),
        K,
        None,
        iterationsCount=iterations,
        reprojectionError=threshold_px,
        confidence=0.9999,
        flags=cv2.SOLVEPNP_EPNP,
    )
    if not ok or idx is None or len(idx) < min_inliers:
        return None
    inl = np.zeros(len(X), bool)
    inl[idx.ravel()] = True
    rvec, tvec = cv2.solvePnPRefineLM(X[inl], x[inl], K, None, rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]
    uv, z = project(K, R, tvec.ravel(), X)
    inl = (z > 0) & (np.linalg.norm(uv - x, axis=1) <= threshold_px)
    if inl.sum() < min_inliers:
        return None
    return R, tvec.ravel(), inl


def register_relative(
    pose_j: tuple[np.ndarray, np.ndarray],
    rel: tuple[np.ndarray, np.ndarray],
    X: np.ndarray,
    x: np.ndarray,
    K: np.ndarray,
    threshold_px: float = 2.0,
    min_points: int = 3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """cam_from_world of a view from its relative pose to a registered view j
    (cam_from_cam_j: R, unit t, by `recoverPose`) and the scale of t from the few world
    points X it sees at pixels x: each point gives the scale that puts it on its ray,
    the median is kept. For views that see too few points for PnP (wide baselines,
    three-view tracks rare); None without `min_points` points that agree."""
    Rj, tj = pose_j
    R_rel, t_rel = rel[0], np.asarray(rel[1], float).reshape(3)
    if len(X) < min_points:
        return None
    a = (X @ Rj.T + tj) @ R_rel.T  # the points in the new camera, before the translation
    rays = np.c_[(x - K[:2, 2]) / K[[0, 1], [0, 1]], np.ones(len(x))]
    rt = np.cross(rays, t_rel[None])
    ra = np.cross(rays, a)
    denom = np.sum(rt * rt, 1)
    ok = denom > 1e-12
    if ok.sum() < min_points:
        return None
    scales = -np.sum(rt[ok] * ra[ok], 1) / denom[ok]
    scale = float(np.median(scales))
    if scale <= 0:
        return None
    R, t = R_rel @ Rj, R_rel @ tj + scale * t_rel
    uv, z = project(K, R, t, X)
    inl = (z > 0) & (np.linalg.norm(uv - x, axis=1) <= threshold_px)
    if inl.sum() < min_points:
        return None
    return R, t, inl


# ----------------------------------------------------------------- bundle adjustment


def rotate(rvecs: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Each point rotated by its axis-angle vector (Rodrigues), both (N, 3)."""
    theta = np.linalg.norm(rvecs, axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(theta > 1e-12, rvecs / theta, 0.0)
    cos, sin = np.cos(theta), np.sin(theta)
    dot = np.sum(k * X, axis=1, keepdims=True)
    return X * cos + np.cross(k, X) * sin + k * dot * (1 - cos)


@dataclass(frozen=True)
class Observations:
    """Which camera sees which point where: cam (M,), point (M,), xy (M, 2)."""

    cam: np.ndarray
    point: np.ndarray
    xy: np.ndarray


def reprojection_errors(
    K: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray, points: np.ndarray, obs: Observations
) -> np.ndarray:
    """Pixel error of every observation (M,); infinite behind the camera."""
    Xc = rotate(rvecs[obs.cam], points[obs.point]) + tvecs[obs.cam]
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = Xc[:, :2] / z[:, None] * K[[0, 1], [0, 1]] + K[:2, 2]
    err = np.linalg.norm(uv - obs.xy, axis=1)
    return np.where(z > 0, err, np.inf)


@dataclass(frozen=True)
class BAResult:
    rvecs: np.ndarray
    tvecs: np.ndarray
    points: np.ndarray
    rms_before_px: float
    rms_after_px: float
    evaluations: int


@functools.cache
def _numpy_openblas() -> tuple | None:
    """numpy's OpenBLAS thread count (get, set), where it is the scipy-openblas build."""
    try:
        with open("/proc/self/maps") as f:
            found = re.findall(r"(/\S*numpy\.libs/\S*openblas\S*\.so\S*)", f.read())
        if not found:
            return None
        lib = ctypes.CDLL(found[0])
        for stem in ("scipy_openblas", "openblas"):
            for tail in ("64_", ""):
                get = getattr(lib, f"{stem}_get_num_threads{tail}", None)
                put = getattr(lib, f"{stem}_set_num_threads{tail}", None)
                if get is not None and put is not None:
                    get.restype = ctypes.c_int
                    put.argtypes = [ctypes.c_int]
                    return get, put
    except OSError:
        return None
    return None


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """numpy's OpenBLAS on one thread for the block: the sparse solver's thousands of
    small vector products (lsmr) took 10× longer with OpenBLAS's threads on two busy
    cores (14.5 s against 1.5 s for one adjustment of 10 Temple views)."""
    blas = _numpy_openblas()
    if blas is None:
        yield
        return
    get, put = blas
    before = get()
    put(1)
    try:
        yield
    finally:
        put(before)


def skew(v: np.ndarray) -> np.ndarray:
    """[v]× of each row of v (N, 3): (N, 3, 3)."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def left_jacobian(phi: np.ndarray) -> np.ndarray:
    """SO(3)'s left Jacobian of each axis-angle row (N, 3): d exp(φ)x/dφ = -[exp(φ)x]× J."""
    theta = np.linalg.norm(phi, axis=1)[:, None, None]
    S = skew(phi)
    small = theta < 1e-8
    th = np.where(small, 1.0, theta)
    a = np.where(small, 0.5, (1 - np.cos(th)) / th**2)
    b = np.where(small, 1.0 / 6.0, (th - np.sin(th)) / th**3)
    return np.eye(3)[None] + a * S + b * (S @ S)


def bundle_adjust(
    K: np.ndarray,
    rvecs: np.ndarray,
    tvecs: np.ndarray,
    points: np.ndarray,
    obs: Observations,
    fixed_cams: tuple[int, ...] = (0,),
    huber_px: float | None = 1.0,
    max_evaluations: int = 50,
) -> BAResult:
    """Poses and points that minimise the Huber-robust reprojection error, by SciPy's
    trust-region least squares with an analytic sparse Jacobian (a residual pair depends
    on one pose and one point). A rotation is its starting one times a small update,
    R = exp(δ) R₀ (δ axis-angle, from 0), which stays well posed at any rotation (an
    axis-angle vector of R itself is singular at 180°, where many cameras of a ring or a
    flipped photo are). The cameras in `fixed_cams` hold the gauge (one fixed pose; the
    scale stays free and the trust region keeps it). In and out, rotations are
    axis-angle vectors (`cv2.Rodrigues`)."""
    n_cam, n_pt = len(rvecs), len(points)
    fixed = set(fixed_cams)
    free = np.array([c not in fixed for c in range(n_cam)])
    slot = np.cumsum(free) - 1  # a free camera's index among the free ones
    n_free = int(free.sum())
    R0 = np.array([cv2.Rodrigues(np.asarray(r, float).reshape(3, 1))[0] for r in rvecs])
    t0 = np.asarray(tvecs, float).reshape(-1, 3)
    f = K[[0, 1], [0, 1]]
    m = len(obs.cam)
    # the sparsity pattern, fixed: per residual row 6 pose columns (free cameras), 3 point
    rows = np.repeat(np.arange(2 * m), 9).reshape(2 * m, 9)
    cam_cols = 6 * slot[obs.cam][:, None] + np.arange(6)[None]
    pt_cols = 6 * n_free + 3 * obs.point[:, None] + np.arange(3)[None]
    cols = np.repeat(np.c_[cam_cols, pt_cols], 2, axis=0)
    mask = np.ones((2 * m, 9), bool)
    mask[~np.repeat(free[obs.cam], 2), :6] = False
    rows, cols = rows[mask], cols[mask]
    # The scale: the distance from the first fixed camera to the first free one that is
    # away from it stays as it was (one stiff residual), so no direction of the problem
    # is free (a free scale left the sparse solver iterating on a singular system).
    centres0 = -np.einsum("nji,nj->ni", R0, t0)
    anchor = next((c for c in range(n_cam) if not free[c]), None)
    held = None
    if anchor is not None:
        far = [
            c
            for c in range(n_cam)
            if free[c] and np.linalg.norm(centres0[c] - centres0[anchor]) > 1e-9
        ]
        held = far[0] if far else None
    if held is not None:
        c_anchor = centres0[anchor]
        d0 = float(np.linalg.norm(centres0[held] - c_anchor))
        weight = 1e4 / d0  # a relative scale change of 1e-4 costs as much as 1 px
        rows = np.r_[rows, np.full(6, 2 * m)]
        cols = np.r_[cols, 6 * slot[held] + np.arange(6)]
    shape = (2 * m + (held is not None), 6 * n_free + 3 * n_pt)

    def unpack(p: np.ndarray):
        delta = np.zeros((n_cam, 3))
        t = t0.copy()
        d = p[: 6 * n_free].reshape(-1, 6)
        delta[free], t[free] = d[:, :3], d[:, 3:]
        dR = np.array([cv2.Rodrigues(v.reshape(3, 1))[0] for v in delta])
        return delta, dR @ R0, t, p[6 * n_free :].reshape(-1, 3)

    def camera_points(p: np.ndarray):
        delta, R, t, pts = unpack(p)
        RX = np.einsum("nij,nj->ni", R[obs.cam], pts[obs.point])
        Xc = RX + t[obs.cam]
        z = np.where(np.abs(Xc[:, 2]) < 1e-9, 1e-9, Xc[:, 2])
        return delta, R, RX, Xc, z

    def scale_term(p: np.ndarray):
        """t_h + R_h c_a = R_h (c_a - c_h): its norm is the held distance."""
        delta, R, t, _ = unpack(p)
        v = t[held] + R[held] @ c_anchor
        return delta, R, v, float(np.linalg.norm(v))

    def residuals(p: np.ndarray) -> np.ndarray:
        _, _, _, Xc, z = camera_points(p)
        uv = Xc[:, :2] / z[:, None] * f + K[:2, 2]
        r = (uv - obs.xy).ravel()
        if held is None:
            return r
        return np.r_[r, weight * (scale_term(p)[3] - d0)]

    def jac_fn(p: np.ndarray) -> csr_matrix:
        delta, R, RX, Xc, z = camera_points(p)
        P = np.zeros((m, 2, 3))  # d(u, v)/d(camera point)
        P[:, 0, 0] = f[0] / z
        P[:, 0, 2] = -f[0] * Xc[:, 0] / z**2
        P[:, 1, 1] = f[1] / z
        P[:, 1, 2] = -f[1] * Xc[:, 1] / z**2
        J_rot = -skew(RX) @ left_jacobian(delta)[obs.cam]
        vals = np.concatenate([P @ J_rot, P, P @ R[obs.cam]], axis=2)  # (m, 2, 9)
        vals = vals.reshape(2 * m, 9)[mask]
        if held is not None:
            d_h, R_h, v, norm = scale_term(p)
            u = v / max(norm, 1e-300)
            Rc = (R_h[held] @ c_anchor)[None]
            d_rot = u @ (-skew(Rc)[0] @ left_jacobian(d_h[held][None])[0])
            vals = np.r_[vals, weight * d_rot, weight * u]
        return csr_matrix((vals, (rows, cols)), shape=shape)

    p0 = np.r_[np.c_[np.zeros((n_free, 3)), t0[free]].ravel(), np.asarray(points, float).ravel()]
    r0 = residuals(p0)
    # Plain least squares first: from a start whose errors all exceed the Huber scale,
    # the robust loss alone crawls (50 evaluations left 7 px of a 14 px start where the
    # plain loss took 5 to reach the noise); then the Huber loss from there.
    options = dict(jac=jac_fn, method="trf", tr_solver="lsmr", x_scale="jac", xtol=1e-10)
    with one_blas_thread():
        sol = least_squares(
            residuals, p0, loss="linear", max_nfev=max_evaluations, ftol=1e-8, **options
        )
        evaluations = int(sol.nfev)
        if huber_px is not None:
            sol = least_squares(
                residuals,
                sol.x,
                loss="huber",
                f_scale=huber_px,
                max_nfev=max(1, max_evaluations // 2),
                ftol=1e-6,
                **options,
            )
            evaluations += int(sol.nfev)
    _, R, t, pts = unpack(sol.x)
    return BAResult(
        rvecs=np.array([cv2.Rodrigues(r)[0].ravel() for r in R]),
        tvecs=t,
        points=pts,
        rms_before_px=float(np.sqrt(np.mean(r0**2) * 2)),
        rms_after_px=float(np.sqrt(np.mean(sol.fun**2) * 2)),
        evaluations=evaluations,
    )


# ----------------------------------------------------------------------- fisheye


def fisheye_pinhole_maps(
    K: np.ndarray, D: np.ndarray, size: tuple[int, int], fov_deg: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remap tables (`cv2.fisheye` undistortion) from a fisheye image of `size` (w, h) to
    a pinhole view of the same size and centre whose horizontal field of view is
    `fov_deg` (< 180); with the pinhole K. The rest of the fisheye image is cropped."""
    w, h = size
    f = (w / 2) / math.tan(math.radians(fov_deg) / 2)
    Kp = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    m1, m2 = cv2.fisheye.initUndistortRectifyMap(K, D, np.eye(3), Kp, (w, h), cv2.CV_32FC1)
    return m1, m2, Kp


def pinhole_to_fisheye_pixels(
    xy: np.ndarray, Kp: np.ndarray, K: np.ndarray, D: np.ndarray
) -> np.ndarray:
    """Pixels of the pinhole view back in the fisheye image (the inverse of the maps)."""
    if len(xy) == 0:
        return xy.reshape(0, 2)
    norm = (xy - Kp[:2, 2]) / Kp[[0, 1], [0, 1]]
    return cv2.fisheye.distortPoints(norm.reshape(-1, 1, 2), K, D).reshape(-1, 2)


# ------------------------------------------------------------------------- tracks


def build_tracks(
    n_keypoints: list[int], matches: dict[tuple[int, int], np.ndarray]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Tracks from pairwise matches (union-find over keypoints): a list of (L, 2) arrays
    of (image, keypoint), and per image the track of each keypoint (-1: none). A track
    that holds two keypoints of one image is inconsistent and dropped."""
    offset = np.r_[0, np.cumsum(n_keypoints)]
    parent = np.arange(offset[-1])

    def find(a: int) -> int:
        root = a
        while parent[root] != root:
            root = parent[root]
        while parent[a] != root:
            parent[a], a = root, parent[a]
        return root

    for (i, j), m in matches.items():
        for a, b in zip(offset[i] + m[:, 0], offset[j] + m[:, 1], strict=True):
            ra, rb = find(int(a)), find(int(b))
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(a) for a in range(offset[-1])], dtype=int)
    image_of = np.repeat(np.arange(len(n_keypoints)), n_keypoints)
    order = np.argsort(roots, kind="stable")
    bounds = np.flatnonzero(np.diff(roots[order])) + 1
    tracks: list[np.ndarray] = []
    track_of = [np.full(n, -1, int) for n in n_keypoints]
    for group in np.split(order, bounds):
        if len(group) < 2:
            continue
        imgs = image_of[group]
        if len(np.unique(imgs)) != len(imgs):
            continue
        tid = len(tracks)
        elems = np.c_[imgs, group - offset[imgs]]
        tracks.append(elems)
        for im, kp in elems:
            track_of[im][kp] = tid
    return tracks, track_of


# ------------------------------------------------------------------ incremental SfM


@dataclass(frozen=True)
class SfmOptions:
    """fundamental_px: RANSAC threshold of the pair check; min_pair_inliers: a pair with
    fewer inliers is not matched; init_min_angle_deg: the initial pair's points must be
    seen under this angle (median); pnp_px / min_pnp_inliers: registration; tri_px /
    tri_min_angle_deg: triangulation filters; bundle: adjust after each registration
    that grows the model by ba_growth (and at the end); max_reg_trials: how often a view
    that failed PnP is tried again; relative_fallback: when no view registers by PnP,
    register the one with most verified matches to a registered view by `recoverPose`
    and the scale from min_scale_points points or more (`register_relative`);
    pose_guided_deg: once every view that can be is registered, the pairs of registered
    views whose optical axes are within this angle and that matching did not link (or
    linked with fewer matches) are matched under the F of their estimated poses
    (`guided_matches`, the same ratio, pose_guided_px wide), the points triangulated again from
    the longer tracks, then the final adjustment; None: off. On Temple's sparse ring the
    views two apart (45°) are rarely linked by matching alone, and the chain of
    two-view links bends without them."""

    fundamental_px: float = 1.0
    min_pair_inliers: int = 20
    init_min_angle_deg: float = 3.0
    init_candidates: int = 20
    pnp_px: float = 2.0
    min_pnp_inliers: int = 20
    tri_px: float = 2.0
    tri_min_angle_deg: float = 1.0
    filter_px: float = 2.0
    bundle: bool = True
    ba_growth: float = 1.2
    ba_max_evaluations: int = 30
    ba_final_evaluations: int = 100
    huber_px: float | None = 1.0
    max_reg_trials: int = 3
    relative_fallback: bool = True
    min_scale_points: int = 3
    pose_guided_deg: float | None = 50.0
    pose_guided_px: float = 2.0
    ratio: float = 0.65


@dataclass
class SfmResult:
    """Registered views → cam_from_world (R, t); points (P, 3) with their tracks (lists
    of (image, keypoint) that the final model keeps); a log of what happened."""

    poses: dict[int, tuple[np.ndarray, np.ndarray]]
    points: np.ndarray
    point_tracks: list[np.ndarray]
    initial_pair: tuple[int, int] | None
    stats: dict = field(default_factory=dict)


def epipolar_distances(F: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Symmetric epipolar distance (px) of every point of x1 (N, 2) to every one of x2
    (M, 2) under F (x2ᵀ F x1 = 0): the larger of the two point-to-line distances, (N, M)."""
    h1 = np.c_[x1, np.ones(len(x1))]
    h2 = np.c_[x2, np.ones(len(x2))]
    l2 = h1 @ F.T  # lines in image 2, one per point of image 1
    l1 = h2 @ F  # lines in image 1, one per point of image 2
    alg = np.abs(l2 @ h2.T)  # |x2ᵀ F x1|, (N, M)
    d2 = alg / (np.linalg.norm(l2[:, :2], axis=1)[:, None] + 1e-300)
    d1 = alg / (np.linalg.norm(l1[:, :2], axis=1)[None, :] + 1e-300)
    return np.maximum(d1, d2)


def guided_matches(
    f1: Features, f2: Features, F: np.ndarray, ratio: float = 0.65, threshold_px: float = 2.0
) -> np.ndarray:
    """Matches found again under a pair's fundamental matrix: for each keypoint of the
    first image, its two nearest descriptors among the second image's keypoints within
    `threshold_px` of its epipolar line, kept by Lowe's ratio test; one to one (the
    closest wins). The same ratio as the first matching finds more here, since the
    epipolar band leaves few look-alikes to compete."""
    if len(f1.xy) < 2 or len(f2.xy) < 2:
        return np.zeros((0, 2), int)
    band = epipolar_distances(F, f1.xy, f2.xy) <= threshold_px
    a, b = f1.desc.astype(np.float32), f2.desc.astype(np.float32)
    d2 = np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None, :] - 2.0 * (a @ b.T)
    d2 = np.where(band, np.maximum(d2, 0.0), np.inf)
    order = np.argpartition(d2, 1, axis=1)[:, :2]
    rows = np.arange(len(a))
    first = np.where(d2[rows, order[:, 0]] <= d2[rows, order[:, 1]], order[:, 0], order[:, 1])
    second = np.where(first == order[:, 0], order[:, 1], order[:, 0])
    best, next_ = np.sqrt(d2[rows, first]), np.sqrt(d2[rows, second])
    ok = np.isfinite(best) & (best < ratio * next_)  # a lone candidate: next is inf, kept
    if not ok.any():
        return np.zeros((0, 2), int)
    q, t, dist = rows[ok], first[ok], best[ok]
    keep = np.lexsort((dist, t))  # by target, closest first
    t_sorted = t[keep]
    lead = np.r_[True, t_sorted[1:] != t_sorted[:-1]]
    out = np.c_[q[keep][lead], t_sorted[lead]]
    return out[np.argsort(out[:, 0])]


def verify_pairs(
    features: list[Features],
    pairs: list[tuple[int, int]],
    ratio: float = 0.65,
    threshold_px: float = 1.0,
    min_inliers: int = 20,
    guided_px: float | None = None,
) -> dict[tuple[int, int], np.ndarray]:
    """Ratio-test matches of each pair that a RANSAC fundamental matrix keeps; with
    `guided_px`, the pair's matches are then found again under that F (`guided_matches`,
    the same ratio) and kept where they lie within `threshold_px` of their epipolar lines."""
    out = {}
    for i, j in pairs:
        m = match_ratio(features[i].desc, features[j].desc, ratio)
        if len(m) < min_inliers:
            continue
        F, inl = fundamental_inliers(features[i].xy[m[:, 0]], features[j].xy[m[:, 1]], threshold_px)
        if inl.sum() < min_inliers:
            continue
        m = m[inl]
        if guided_px is not None:
            g = guided_matches(features[i], features[j], F, ratio, guided_px)
            d = epipolar_distances(F, features[i].xy[g[:, 0]], features[j].xy[g[:, 1]])
            g = g[np.diagonal(d) <= threshold_px] if len(g) else g
            if len(g) > len(m):
                m = g
        out[(i, j)] = m
    return out


class _Model:
    """The growing reconstruction: poses, points per track, observations from tracks."""

    def __init__(self, features, tracks, track_of, K, opt):
        self.f, self.tracks, self.track_of, self.K, self.opt = features, tracks, track_of, K, opt
        self.poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.X = np.zeros((len(tracks), 3))
        self.has = np.zeros(len(tracks), bool)

    def correspondences(self, im: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Keypoints of a view whose track has a point: (kp idx, track ids, xy)."""
        tid = self.track_of[im]
        kp = np.flatnonzero((tid >= 0) & self.has[np.maximum(tid, 0)])
        return kp, tid[kp], self.f[im].xy[kp]

    def triangulate_new(self, im: int) -> int:
        """Points for the tracks seen in `im` and in another registered view that have
        none yet, from the first such view whose pair passes the filters."""
        kp_i = np.flatnonzero(self.track_of[im] >= 0)
        tids = self.track_of[im][kp_i]
        keep = ~self.has[tids]
        by_view: dict[int, list[tuple[int, int, int]]] = {}
        for a, t in zip(kp_i[keep], tids[keep], strict=True):
            for j, b in self.tracks[t]:
                if j != im and j in self.poses:
                    by_view.setdefault(int(j), []).append((int(a), int(b), int(t)))
        added = 0
        for j, rows in by_view.items():
            a, b, t = (np.array(v) for v in zip(*rows, strict=True))
            todo = ~self.has[t]
            if not todo.any():
                continue
            a, b, t = a[todo], b[todo], t[todo]
            X, ok = triangulate(
                self.K,
                self.poses[im],
                self.poses[j],
                self.f[im].xy[a],
                self.f[j].xy[b],
                self.opt.tri_px,
                self.opt.tri_min_angle_deg,
            )
            self.X[t[ok]] = X[ok]
            self.has[t[ok]] = True
            added += int(ok.sum())
        return added

    def observations(self) -> tuple[Observations, np.ndarray, list[int]]:
        """Every observation of a point in a registered view; the point ids (tracks) of
        the point index and the camera order."""
        cams = sorted(self.poses)
        cam_idx = {c: k for k, c in enumerate(cams)}
        pts = np.flatnonzero(self.has)
        c_l, p_l, xy_l = [], [], []
        for k, t in enumerate(pts):
            for im, kp in self.tracks[t]:
                if im in cam_idx:
                    c_l.append(cam_idx[im])
                    p_l.append(k)
                    xy_l.append(self.f[im].xy[kp])
        obs = Observations(
            np.array(c_l, int), np.array(p_l, int), np.array(xy_l, float).reshape(-1, 2)
        )
        return obs, pts, cams

    def arrays(self, cams: list[int]) -> tuple[np.ndarray, np.ndarray]:
        rv = np.array([cv2.Rodrigues(self.poses[c][0])[0].ravel() for c in cams])
        tv = np.array([self.poses[c][1] for c in cams])
        return rv, tv

    def filter(self) -> int:
        """Drop points seen within filter_px in fewer than two registered views or under
        less than the triangulation angle; the number dropped."""
        obs, pts, cams = self.observations()
        if not len(pts):
            return 0
        rv, tv = self.arrays(cams)
        err = reprojection_errors(self.K, rv, tv, self.X[pts], obs)
        good = err <= self.opt.filter_px
        n_good = np.bincount(obs.point[good], minlength=len(pts))
        # the largest angle between the good observations' rays and the first one
        centres = np.array([centre(*self.poses[c]) for c in cams])
        ray = centres[obs.cam] - self.X[pts][obs.point]
        ray /= np.linalg.norm(ray, axis=1, keepdims=True) + 1e-300
        first = np.full((len(pts), 3), np.nan)
        seen = np.zeros(len(pts), bool)
        for k in np.flatnonzero(good):
            p = obs.point[k]
            if not seen[p]:
                first[p], seen[p] = ray[k], True
        cos = np.einsum("ij,ij->i", ray, first[obs.point])
        min_cos = np.full(len(pts), 1.0)
        np.minimum.at(min_cos, obs.point[good], cos[good])
        wide = np.arccos(np.clip(min_cos, -1, 1)) >= math.radians(self.opt.tri_min_angle_deg)
        bad = (n_good < 2) | ~wide
        self.has[pts[bad]] = False
        return int(bad.sum())

    def adjust(self, max_evaluations: int) -> dict:
        """Bundle adjustment over the observations within filter_px (after `filter`,
        every point has two or more): outlying track members stay out of it."""
        self.filter()
        obs, pts, cams = self.observations()
        rv, tv = self.arrays(cams)
        good = reprojection_errors(self.K, rv, tv, self.X[pts], obs) <= self.opt.filter_px
        obs = Observations(obs.cam[good], obs.point[good], obs.xy[good])
        res = bundle_adjust(
            self.K,
            rv,
            tv,
            self.X[pts],
            obs,
            fixed_cams=(0,),
            huber_px=self.opt.huber_px,
            max_evaluations=max_evaluations,
        )
        for k, c in enumerate(cams):
            self.poses[c] = (cv2.Rodrigues(res.rvecs[k])[0], res.tvecs[k])
        self.X[pts] = res.points
        return {"views": len(cams), "points": len(pts), "rms_px": res.rms_after_px}


def choose_initial_pair(
    features: list[Features], verified: dict[tuple[int, int], np.ndarray], K, opt: SfmOptions
):
    """The pair with the most points triangulated under init_min_angle_deg after
    `recoverPose` (among the init_candidates pairs with the most inliers); with its
    relative pose and the matches that passed, or None."""
    best = None
    ranked = sorted(verified, key=lambda p: -len(verified[p]))[: opt.init_candidates]
    for i, j in ranked:
        m = verified[(i, j)]
        x1, x2 = features[i].xy[m[:, 0]], features[j].xy[m[:, 1]]
        rel = relative_pose(x1, x2, K, opt.fundamental_px)
        if rel is None:
            continue
        R, t, mask = rel
        pose1 = (np.eye(3), np.zeros(3))
        X, ok = triangulate(K, pose1, (R, t), x1, x2, opt.tri_px, opt.init_min_angle_deg)
        ok &= mask
        score = int(ok.sum())
        if score >= opt.min_pair_inliers and (best is None or score > best[0]):
            best = (score, (i, j), (R, t))
    return best


def incremental_sfm(
    features: list[Features],
    verified: dict[tuple[int, int], np.ndarray],
    K: np.ndarray,
    opt: SfmOptions = SfmOptions(),
) -> SfmResult:
    """Reconstruct views from their features and verified matches: initial pair by the
    essential matrix, then PnP registration of the view that sees most points, each time
    triangulating the tracks it adds, with a bundle adjustment as the model grows when
    `opt.bundle` (and once at the end)."""
    tracks, track_of = build_tracks([len(f.xy) for f in features], verified)
    stats: dict = {"tracks": len(tracks), "pairs": len(verified), "bundle": [], "failed_pnp": {}}
    init = choose_initial_pair(features, verified, K, opt)
    if init is None:
        stats["reason"] = "no initial pair"
        return SfmResult({}, np.zeros((0, 3)), [], None, stats)
    _, (i, j), (R, t) = init
    model = _Model(features, tracks, track_of, K, opt)
    model.poses[i] = (np.eye(3), np.zeros(3))
    model.poses[j] = (R, t)
    model.triangulate_new(j)
    model.filter()
    if opt.bundle:
        stats["bundle"].append(model.adjust(opt.ba_max_evaluations))
        model.filter()
    last_ba = 2
    trials: dict[int, int] = {}
    while True:
        todo = [k for k in range(len(features)) if k not in model.poses]
        counts = {k: len(model.correspondences(k)[0]) for k in todo}
        cands = sorted(
            (k for k in todo if trials.get(k, 0) < opt.max_reg_trials and counts[k] > 0),
            key=lambda k: -counts[k],
        )
        registered = None
        for k in cands:
            kp, tid, xy = model.correspondences(k)
            reg = register_pnp(model.X[tid], xy, K, opt.pnp_px, opt.min_pnp_inliers)
            log.debug(
                "view %d: %d 2D-3D matches, %s",
                k,
                len(kp),
                "failed" if reg is None else f"{int(reg[2].sum())} inliers",
            )
            if reg is None:
                trials[k] = trials.get(k, 0) + 1
                stats["failed_pnp"][k] = trials[k]
                continue
            R, t, _ = reg
            model.poses[k] = (R, t)
            registered = k
            break
        if registered is None and opt.relative_fallback:
            registered = _register_by_pair(model, verified, todo, stats)
        if registered is None:
            break
        added = model.triangulate_new(registered)
        dropped = model.filter()
        log.debug("view %d: %d points added, %d dropped", registered, added, dropped)
        if opt.bundle and len(model.poses) >= last_ba * opt.ba_growth:
            stats["bundle"].append(model.adjust(opt.ba_max_evaluations))
            model.filter()
            last_ba = len(model.poses)
    if opt.pose_guided_deg is not None and len(model.poses) > 2:
        model = _densify(model, verified, stats)
    if opt.bundle:  # a final, longer adjustment, then once more after its filter
        stats["bundle"].append(model.adjust(opt.ba_final_evaluations))
        stats["bundle"].append(model.adjust(opt.ba_max_evaluations))
        model.filter()
    obs, pts, cams = model.observations()
    rv, tv = model.arrays(cams)
    err = reprojection_errors(K, rv, tv, model.X[pts], obs)
    good = err <= opt.filter_px
    cam_ids = np.array(cams, int)
    order = np.argsort(obs.point[good], kind="stable")
    sel_p, sel_c = obs.point[good][order], cam_ids[obs.cam[good][order]]
    starts = np.searchsorted(sel_p, np.arange(len(pts) + 1))
    point_tracks = []
    for k in range(len(pts)):
        images = sel_c[starts[k] : starts[k + 1]]
        point_tracks.append(np.c_[images, _kp_of(model, pts[k], images)].astype(int))
    stats["reprojection_rms_px"] = float(np.sqrt(np.mean(err[good] ** 2))) if good.any() else None
    return SfmResult(dict(model.poses), model.X[pts].copy(), point_tracks, (i, j), stats)


def fundamental_from_poses(K: np.ndarray, pose1, pose2) -> np.ndarray:
    """F of two posed views of one pinhole camera (x2ᵀ F x1 = 0)."""
    R = pose2[0] @ pose1[0].T
    t = np.asarray(pose2[1]) - R @ np.asarray(pose1[1])
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Ki = np.linalg.inv(K)
    return Ki.T @ tx @ R @ Ki


def _densify(model: _Model, verified: dict, stats: dict) -> _Model:
    """The model with pose-guided matches (see SfmOptions.pose_guided_deg): new tracks
    from all matches, the poses kept, every point triangulated again and filtered."""
    opt, K, f = model.opt, model.K, model.f
    cams = sorted(model.poses)
    axes = {c: model.poses[c][0][2] for c in cams}
    matches = dict(verified)
    added = 0
    for a_i, i in enumerate(cams):
        for j in cams[a_i + 1 :]:
            if math.degrees(math.acos(np.clip(axes[i] @ axes[j], -1, 1))) > opt.pose_guided_deg:
                continue
            F = fundamental_from_poses(K, model.poses[i], model.poses[j])
            g = guided_matches(f[i], f[j], F, opt.ratio, opt.pose_guided_px)
            if len(g) >= opt.min_pair_inliers and len(g) > len(matches.get((i, j), ())):
                added += (i, j) not in matches
                matches[(i, j)] = g
    tracks, track_of = build_tracks([len(x.xy) for x in f], matches)
    dense = _Model(f, tracks, track_of, K, opt)
    dense.poses = dict(model.poses)
    for c in cams:
        dense.triangulate_new(c)
    dense.filter()
    stats["pose_guided"] = {"pairs_added": added, "pairs": len(matches), "tracks": len(tracks)}
    log.debug("pose-guided matching: %d pairs added, %d tracks", added, len(tracks))
    return dense


def _register_by_pair(
    model: _Model, verified: dict[tuple[int, int], np.ndarray], todo: list[int], stats: dict
) -> int | None:
    """Register one view by its relative pose to a registered one (see SfmOptions)."""
    opt, K, f = model.opt, model.K, model.f
    links = []
    for (a, b), m in verified.items():
        if a in model.poses and b in todo:
            links.append((len(m), b, a, m[:, 1], m[:, 0]))
        elif b in model.poses and a in todo:
            links.append((len(m), a, b, m[:, 0], m[:, 1]))
    for _, k, j, kp_k, kp_j in sorted(links, key=lambda r: -r[0]):
        rel = relative_pose(f[j].xy[kp_j], f[k].xy[kp_k], K, opt.fundamental_px)
        if rel is None:
            continue
        kp, tid, xy = model.correspondences(k)
        reg = register_relative(
            model.poses[j], rel[:2], model.X[tid], xy, K, opt.pnp_px, opt.min_scale_points
        )
        log.debug(
            "view %d by its pair with %d: %d points for the scale, %s",
            k,
            j,
            len(kp),
            "failed" if reg is None else f"{int(reg[2].sum())} agree",
        )
        if reg is not None:
            model.poses[k] = reg[:2]
            stats.setdefault("registered_by_pair", []).append([k, j, int(reg[2].sum())])
            return k
    return None


def _kp_of(model: _Model, track: int, images: np.ndarray) -> np.ndarray:
    lookup = {int(im): int(kp) for im, kp in model.tracks[track]}
    return np.array([lookup[int(im)] for im in images], int)
