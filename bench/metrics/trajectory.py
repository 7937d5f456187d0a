"""Trajectory metrics: Umeyama alignment, ATE, RPE per metre, scale error."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Similarity:
    """x ↦ scale · R x + t."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(x) @ self.rotation.T + self.translation

    def apply_rotation(self, r: np.ndarray) -> np.ndarray:
        return self.rotation @ r

    def matrix(self) -> np.ndarray:
        """The 4 × 4 matrix [s R | t] (row-major), as scores.json records it."""
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = self.scale * self.rotation, self.translation
        return m

    def then(self, move: np.ndarray) -> Similarity:
        """This similarity followed by the rigid 4 × 4 `move` (an ICP refinement)."""
        r, t = move[:3, :3], move[:3, 3]
        return Similarity(self.scale, r @ self.rotation, r @ self.translation + t)


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Similarity:
    """Least-squares similarity (or rigid transform) taking src points (N, 3) onto dst."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if len(src) < 3:
        raise ValueError("alignment needs at least 3 corresponding points")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    cov = b.T @ a / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1
    rot = u @ sign @ vt
    var = (a**2).sum() / len(src)
    scale = float(np.trace(np.diag(d) @ sign) / var) if with_scale else 1.0
    return Similarity(scale, rot, mu_d - scale * rot @ mu_s)


def sim3_from_poses(
    est_poses: np.ndarray, true_poses: np.ndarray, lever: float, with_scale: bool = True
) -> Similarity:
    """The similarity (with_scale=False: the rigid motion) taking estimated world_from_cam
    poses onto the truth's, from the centres and the orientations: Umeyama over each
    camera centre and the tips of its three axes, `lever` metres long in the truth
    (lever / s in the estimate, s the centres' scale). In a straight pipe (or a robot's
    linear steps) the centres are nearly collinear and leave the roll about the line free
    (11° on `tiny`); the axes fix it, weighted as a turn matters at `lever` (the pipe's
    radius: where the wall is). Well posed from a single pose; falls back to scale 1
    where the centres do not spread (a probe that did not move)."""
    est_poses, true_poses = np.asarray(est_poses, float), np.asarray(true_poses, float)
    if len(est_poses) == 0:
        raise ValueError("alignment needs at least one pose")
    c_est, c_true = est_poses[:, :3, 3], true_poses[:, :3, 3]
    spread = float(((c_est - c_est.mean(0)) ** 2).sum(1).mean())
    scale = 1.0
    if with_scale and spread > 0 and len(est_poses) >= 3:
        scale = umeyama(c_est, c_true, with_scale=True).scale
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0

    def with_axes(poses: np.ndarray, length: float) -> np.ndarray:
        tips = poses[:, :3, 3][:, None, :] + length * np.swapaxes(poses[:, :3, :3], 1, 2)
        return np.concatenate([poses[:, :3, 3], tips.reshape(-1, 3)])

    src, dst = with_axes(est_poses, lever / scale), with_axes(true_poses, lever)
    rot = umeyama(src, dst, with_scale=False).rotation
    t = (dst - scale * src @ rot.T).mean(0)
    return Similarity(scale, rot, t)


def ate_rmse(estimate: np.ndarray, truth: np.ndarray, with_scale: bool) -> tuple[float, Similarity]:
    """Absolute trajectory error (RMSE of camera centres) after the best alignment."""
    t = umeyama(estimate, truth, with_scale)
    err = np.linalg.norm(t.apply(estimate) - truth, axis=1)
    return float(np.sqrt(np.mean(err**2))), t


def path_length(points: np.ndarray) -> np.ndarray:
    """Cumulative distance along a sequence of points."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def rpe_per_metre(est_poses: np.ndarray, true_poses: np.ndarray, segment: float) -> float:
    """RMS relative translation error over segments of `segment` metres travelled, per metre.

    Poses are world_from_cam 4 × 4 (estimates already in metres). For each frame i, j is
    the first frame at least `segment` further along the true path; the error is the
    translation of (T_true_i⁻¹ T_true_j)⁻¹ (T_est_i⁻¹ T_est_j) divided by the distance.
    """
    s = path_length(true_poses[:, :3, 3])
    errs = []
    for i in range(len(s)):
        j = int(np.searchsorted(s, s[i] + segment))
        if j >= len(s):
            break
        rel_t = np.linalg.inv(true_poses[i]) @ true_poses[j]
        rel_e = np.linalg.inv(est_poses[i]) @ est_poses[j]
        delta = np.linalg.inv(rel_t) @ rel_e
        errs.append(np.linalg.norm(delta[:3, 3]) / (s[j] - s[i]))
    return float(np.sqrt(np.mean(np.square(errs)))) if errs else float("nan")
