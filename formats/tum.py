"""TUM trajectories: one `timestamp tx ty tz qx qy qz qw` line per pose, world_from_cam.

Read strictly: every error names the file and the line. Lines starting with '#' and
blank lines are skipped; fields may be separated by spaces or commas.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError
from .files import write_text

FIELDS = "'timestamp tx ty tz qx qy qz qw'"


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions (x, y, z, w), shape (N, 3, 3)."""
    x, y, z, w = np.asarray(q, float).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a 3 × 3 rotation matrix."""
    m = np.asarray(rotation, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        w = np.sqrt(1.0 + tr) / 2
        x, y, z = (
            (m[2, 1] - m[1, 2]) / (4 * w),
            (m[0, 2] - m[2, 0]) / (4 * w),
            (m[1, 0] - m[0, 1]) / (4 * w),
        )
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        q = np.zeros(3)
        q[i] = np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) / 2
        q[j] = (m[j, i] + m[i, j]) / (4 * q[i])
        q[k] = (m[k, i] + m[i, k]) / (4 * q[i])
        w = (m[k, j] - m[j, k]) / (4 * q[i])
        x, y, z = q
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def tum_text(times: np.ndarray, poses: np.ndarray) -> str:
    rows = []
    for t, pose in zip(times, poses, strict=True):
        q = matrix_to_quat(pose[:3, :3])
        x, y, z = pose[:3, 3]
        rows.append(f"{t:.6f} {x:.9f} {y:.9f} {z:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
    return "\n".join(rows) + "\n"


def write_tum(path: Path, times: np.ndarray, poses: np.ndarray) -> None:
    """world_from_cam 4 × 4 poses at their timestamps (s)."""
    write_text(path, tum_text(times, poses))


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(timestamps, world_from_cam 4 × 4 poses, line numbers) of a TUM file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: missing (expected a TUM trajectory {FIELDS} per line)")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable TUM text file ({exc})") from None
    rows, numbers = [], []
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = text.replace(",", " ").split()
        if len(fields) != 8:
            raise InputError(f"{path}: line {number} has {len(fields)} fields, expected 8 {FIELDS}")
        try:
            values = np.array([float(f) for f in fields])
        except ValueError:
            raise InputError(f"{path}: line {number} holds a field that is not a number") from None
        if not np.all(np.isfinite(values)):
            raise InputError(f"{path}: line {number} holds a non-finite number")
        if np.linalg.norm(values[4:8]) < 1e-9:
            raise InputError(f"{path}: line {number} has a zero quaternion")
        rows.append(values)
        numbers.append(number)
    if not rows:
        raise InputError(f"{path}: no poses (expected {FIELDS} lines)")
    data = np.array(rows)
    q = data[:, 4:8] / np.linalg.norm(data[:, 4:8], axis=1)[:, None]
    poses = np.tile(np.eye(4), (len(data), 1, 1))
    poses[:, :3, :3] = quat_to_matrix(q)
    poses[:, :3, 3] = data[:, 1:4]
    return data[:, 0], poses, np.array(numbers)
