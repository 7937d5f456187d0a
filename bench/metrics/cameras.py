"""Camera metrics against known cameras (a real image set's calibration): the centres
after the Sim(3) that fits them best (`trajectory.umeyama`), and the orientations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .trajectory import Similarity, umeyama


@dataclass(frozen=True)
class CameraErrors:
    """Per camera: centre error after the Sim(3) (in the truth's units) and rotation
    error (rad) after its rotation; the Sim(3) itself."""

    centre: np.ndarray
    rotation: np.ndarray
    alignment: Similarity

    @property
    def centre_rmse(self) -> float:
        return float(np.sqrt(np.mean(self.centre**2)))


def centres(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Camera centres (N, 3) of cam_from_world rotations (N, 3, 3) and translations (N, 3)."""
    return -np.einsum("nji,nj->ni", np.asarray(R, float), np.asarray(t, float))


def rotation_angles(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of Raᵀ Rb for each pair of rotations (N, 3, 3)."""
    trace = np.einsum("nij,nij->n", np.asarray(Ra, float), np.asarray(Rb, float))
    return np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))


def camera_errors(
    est_R: np.ndarray, est_t: np.ndarray, true_R: np.ndarray, true_t: np.ndarray
) -> CameraErrors:
    """Errors of estimated cam_from_world poses against the true ones of the same cameras
    (N ≥ 3): the centres are aligned by Umeyama's Sim(3) (scale, rotation, translation),
    the orientations compared after its rotation (world_from_cam_est carried into the
    truth's world: S.R · R_estᵀ against R_trueᵀ)."""
    est_c, true_c = centres(est_R, est_t), centres(true_R, true_t)
    sim = umeyama(est_c, true_c, with_scale=True)
    err = np.linalg.norm(sim.apply(est_c) - true_c, axis=1)
    world_from_est = np.einsum("ij,nkj->nik", sim.rotation, np.asarray(est_R, float))
    world_from_true = np.transpose(np.asarray(true_R, float), (0, 2, 1))
    return CameraErrors(err, rotation_angles(world_from_est, world_from_true), sim)
