"""Reading what stages need from a COLMAP model (pycolmap.Reconstruction), in one place.

Registered images come in name order, which is video order (formats.names).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pycolmap

from formats.errors import InputError
from formats.names import frame_names


def read_model(path: Path) -> pycolmap.Reconstruction:
    try:
        return pycolmap.Reconstruction(str(path))
    except (ValueError, RuntimeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: not a COLMAP model pycolmap can read ({reason})") from None


def registered_images(rec: pycolmap.Reconstruction) -> list[pycolmap.Image]:
    """The registered images, in name order."""
    return sorted((rec.images[i] for i in rec.reg_image_ids()), key=lambda im: im.name)


def camera_centres(rec: pycolmap.Reconstruction) -> np.ndarray:
    """Camera centres of the registered images, in name order (N, 3)."""
    return np.array([im.projection_center() for im in registered_images(rec)]).reshape(-1, 3)


def world_from_cam(image: pycolmap.Image) -> np.ndarray:
    """The 4 × 4 world_from_cam pose of an image."""
    return np.vstack([image.cam_from_world().inverse().matrix(), [0, 0, 0, 1]])


def rotation_angles(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of Raᵀ Rb for each pair of rotations (N, 3, 3)."""
    trace = np.einsum("nij,nij->n", np.asarray(Ra, float), np.asarray(Rb, float))
    return np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))


def poses_by_name(rec: pycolmap.Reconstruction) -> dict[str, np.ndarray]:
    """Image name → 4 × 4 world_from_cam, in name order."""
    return {im.name: world_from_cam(im) for im in registered_images(rec)}


def model_points(rec: pycolmap.Reconstruction) -> np.ndarray:
    """The 3D points (N, 3)."""
    return np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3)


def first_image_up(rec: pycolmap.Reconstruction) -> np.ndarray:
    """The first registered image's up direction (−y of its camera) in the model frame."""
    return -registered_images(rec)[0].cam_from_world().rotation.matrix()[1]


def link_frames(frames: Path, images: Path) -> None:
    """The extracted frames in an SfM stage's own image folder, as hard links (copies where
    the file system has none): SfM adds frames there, never in the frames stage's folder."""
    images.mkdir(parents=True)
    for name in frame_names(frames):
        try:
            os.link(frames / name, images / name)
        except OSError:
            shutil.copy2(frames / name, images / name)
