"""Image sets with known cameras beside Middlebury's (formats/middlebury.py): a COLMAP
model, or a TUM trajectory with a camera.json. What `borebench check-real` reads.

COLMAP: `FOLDER/images/` and a model (`cameras`, `images`, `points3D` as .bin or .txt) in
`FOLDER/sparse/0/` or `FOLDER/sparse/`: one camera for all images; the images that have
a pose are the set (a model made by a trusted reconstruction, or exported by a scanner).

TUM: `FOLDER/images/`, one trajectory (`FOLDER/*.tum` or TUM RGB-D's `groundtruth.txt`:
`timestamp tx ty tz qx qy qz qw`, world_from_cam) and `FOLDER/camera.json` (a COLMAP
camera; TUM files carry none). Which pose is which image: with TUM RGB-D's `rgb.txt`
(`timestamp filename` per line), the pose nearest in time within `MAX_DT`
(their associate.py's 20 ms); without it, an image named by a number (`000042.png`,
BoreBench's `export --format images`) takes the trajectory's pose of that index, as
BoreBench's truth/trajectory.tum has one pose per video frame.

Views are named by their path relative to FOLDER (`images/000042.png`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError
from .middlebury import KnownView
from .observed import read_camera
from .tum import read_tum

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
MAX_DT = 0.02  # s: TUM RGB-D's associate.py
MODEL_FILES = ("cameras", "images")


def colmap_model_dir(folder: Path) -> Path | None:
    """FOLDER/sparse/0 or FOLDER/sparse where it holds a COLMAP model, else None."""
    for where in (Path(folder) / "sparse" / "0", Path(folder) / "sparse"):
        if all(
            any((where / f"{n}{ext}").is_file() for ext in (".bin", ".txt")) for n in MODEL_FILES
        ):
            return where
    return None


def read_colmap_set(folder: Path) -> tuple[list[KnownView], dict, Path]:
    """The posed images of a COLMAP model under FOLDER, its one camera as camera.json's
    dict, and the model folder."""
    import pycolmap

    folder = Path(folder)
    model_dir = colmap_model_dir(folder)
    if model_dir is None:
        raise InputError(f"{folder}: no COLMAP model in sparse/0/ or sparse/")
    try:
        rec = pycolmap.Reconstruction(str(model_dir))
    except Exception as exc:  # pycolmap raises its own types for corrupt files
        raise InputError(f"{model_dir}: not a readable COLMAP model ({exc})") from None
    if len(rec.cameras) != 1:
        raise InputError(
            f"{model_dir}: {len(rec.cameras)} cameras; check-real takes one camera for all images"
        )
    camera = next(iter(rec.cameras.values()))
    K = np.asarray(camera.calibration_matrix(), float)
    views = []
    for image in sorted(rec.images.values(), key=lambda i: i.name):
        if not image.has_pose:
            continue
        pose = np.asarray(image.cam_from_world().matrix(), float)
        views.append(KnownView(f"images/{image.name}", K, pose[:, :3], pose[:, 3]))
    if len(views) < 3:
        raise InputError(f"{model_dir}: {len(views)} posed images; check-real needs 3 or more")
    cam = {
        "model": camera.model.name,
        "width": int(camera.width),
        "height": int(camera.height),
        "params": [float(p) for p in camera.params],
    }
    return views, cam, model_dir


def find_trajectory(folder: Path) -> Path | None:
    """FOLDER's one TUM trajectory (`*.tum` or `groundtruth.txt`), None where there is none;
    several are refused."""
    found = sorted(Path(folder).glob("*.tum"))
    if (Path(folder) / "groundtruth.txt").is_file():
        found.append(Path(folder) / "groundtruth.txt")
    if len(found) > 1:
        names = ", ".join(p.name for p in found)
        raise InputError(f"{folder}: several trajectories ({names}); keep one")
    return found[0] if found else None


def read_rgb_list(path: Path) -> list[tuple[float, str]]:
    """TUM RGB-D's rgb.txt: (timestamp, file name) per line, comments skipped."""
    rows = []
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = text.split()
        try:
            rows.append((float(fields[0]), fields[1]))
        except (ValueError, IndexError):
            raise InputError(f"{path}: line {number} is not 'timestamp filename'") from None
    return rows


def _pose_views(poses: np.ndarray, pairs: list[tuple[str, int]], K: np.ndarray) -> list[KnownView]:
    views = []
    for name, k in pairs:
        world_from_cam = poses[k]
        R = world_from_cam[:3, :3].T
        views.append(KnownView(name, K, R, -R @ world_from_cam[:3, 3]))
    return views


def read_tum_set(folder: Path) -> tuple[list[KnownView], dict, Path]:
    """The images of FOLDER/images/ with their poses from its TUM trajectory, the camera
    of FOLDER/camera.json, and the trajectory file."""
    folder = Path(folder)
    trajectory = find_trajectory(folder)
    if trajectory is None:
        raise InputError(f"{folder}: no TUM trajectory (*.tum or groundtruth.txt)")
    camera_json = folder / "camera.json"
    if not camera_json.is_file():
        raise InputError(
            f"{camera_json}: missing (a TUM trajectory carries no camera; write the COLMAP "
            "camera {model, width, height, params} there)"
        )
    camera = read_camera(camera_json)
    times, poses, _ = read_tum(trajectory)
    images = folder / "images"
    rgb = folder / "rgb.txt"
    pairs: list[tuple[str, int]] = []
    if rgb.is_file():
        for stamp, name in read_rgb_list(rgb):
            k = int(np.argmin(np.abs(times - stamp)))
            if abs(times[k] - stamp) <= MAX_DT:
                pairs.append((name, k))
        if not pairs:
            raise InputError(
                f"{rgb}: no image within {MAX_DT * 1000:.0f} ms of a pose of {trajectory}"
            )
    else:
        if not images.is_dir():
            raise InputError(f"{images}: missing (the images of the trajectory)")
        files = sorted(p for p in images.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        for path in files:
            if not path.stem.isdigit():
                raise InputError(
                    f"{path}: not named by its pose's index (without rgb.txt, image NNNNNN "
                    f"takes line NNNNNN of {trajectory.name})"
                )
            k = int(path.stem)
            if k >= len(poses):
                raise InputError(f"{path}: index {k}, but {trajectory} holds {len(poses)} poses")
            pairs.append((f"images/{path.name}", k))
    if len(pairs) < 3:
        raise InputError(f"{folder}: {len(pairs)} images with a pose; check-real needs 3 or more")
    K = np.asarray(camera.calibration_matrix(), float)
    cam = {
        "model": camera.model.name,
        "width": int(camera.width),
        "height": int(camera.height),
        "params": [float(p) for p in camera.params],
    }
    return _pose_views(poses, pairs, K), cam, trajectory
