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


def rigid_from_poses(est_poses: np.ndarray, true_poses: np.ndarray) -> Similarity:
    """The rigid motion taking estimated world_from_cam poses onto the truth's, from the
    orientations as well as the centres: well posed even where the centres are collinear
    (a straight pipe, a robot's linear steps), where the centres alone leave the roll
    about the line free. Rotation: the chordal mean of R_true · R_est⁻¹; translation:
    the mean offset of the centres after it."""
    est_poses, true_poses = np.asarray(est_poses, float), np.asarray(true_poses, float)
    if len(est_poses) == 0:
        raise ValueError("alignment needs at least one pose")
    m = np.einsum("nij,nkj->ik", true_poses[:, :3, :3], est_poses[:, :3, :3])
    u, _, vt = np.linalg.svd(m)
    rot = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
    t = (true_poses[:, :3, 3] - est_poses[:, :3, 3] @ rot.T).mean(0)
    return Similarity(1.0, rot, t)
