"""Camera metrics against known cameras (a real image set's calibration): the centres
after the Sim(3) that fits them best (`trajectory.umeyama`), and the orientations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.colmap_model import rotation_angles

from .trajectory import Similarity, umeyama

# Centres this close to a line (second singular value of their spread over the first)
# leave the Sim(3)'s turn about the line undetermined: a camera pushed along a pipe.
COLLINEAR = 0.05


@dataclass(frozen=True)
class CameraErrors:
    """Per camera: centre error after the Sim(3) (in the truth's units) and rotation
    error (rad) after its rotation, or after the rotation that best aligns the
    orientations where the centres lie near a line (`rotation_alignment`); the Sim(3)."""

    centre: np.ndarray
    rotation: np.ndarray
    alignment: Similarity
    rotation_alignment: str = "sim3"  # or "orientations"

    @property
    def centre_rmse(self) -> float:
        return float(np.sqrt(np.mean(self.centre**2)))


def centres(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Camera centres (N, 3) of cam_from_world rotations (N, 3, 3) and translations (N, 3)."""
    return -np.einsum("nji,nj->ni", np.asarray(R, float), np.asarray(t, float))


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation nearest a 3 × 3 matrix (Frobenius)."""
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def is_collinear(points: np.ndarray) -> bool:
    spread = np.linalg.svd(points - points.mean(0), compute_uv=False)
    return bool(spread[0] == 0 or spread[1] < COLLINEAR * spread[0])


def camera_errors(
    est_R: np.ndarray, est_t: np.ndarray, true_R: np.ndarray, true_t: np.ndarray
) -> CameraErrors:
    """Errors of estimated cam_from_world poses against the true ones of the same cameras
    (N ≥ 3): the centres are aligned by Umeyama's Sim(3) (scale, rotation, translation),
    the orientations compared after its rotation (world_from_cam_est carried into the
    truth's world: S.R · R_estᵀ against R_trueᵀ) — or, where the true centres lie near a
    line (COLLINEAR) and the Sim(3) cannot fix the turn about it, after the rotation that
    best carries the estimated orientations onto the true ones."""
    est_c, true_c = centres(est_R, est_t), centres(true_R, true_t)
    sim = umeyama(est_c, true_c, with_scale=True)
    err = np.linalg.norm(sim.apply(est_c) - true_c, axis=1)
    est_R, true_R = np.asarray(est_R, float), np.asarray(true_R, float)
    world_from_true = np.transpose(true_R, (0, 2, 1))
    how, turn = "sim3", sim.rotation
    if is_collinear(true_c):
        # argmin_Q Σ |Q R_estᵀ − R_trueᵀ|²: the nearest rotation to Σ R_trueᵀ R_est
        how, turn = "orientations", nearest_rotation(np.einsum("nji,njk->ik", true_R, est_R))
    world_from_est = np.einsum("ij,nkj->nik", turn, est_R)
    return CameraErrors(err, rotation_angles(world_from_est, world_from_true), sim, how)
