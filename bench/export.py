"""Writing a dataset in the forms other tools read: frames as images, a COLMAP project with
the known camera, the true trajectory as TUM.

Every export is written into OUT.partial and renamed onto OUT when complete, so OUT is
either absent, as it was, or whole.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

from formats.errors import InputError
from formats.images import write_png
from formats.layout import DATASET
from formats.names import frame_name
from formats.observed import read_camera
from formats.video import read_frames

log = logging.getLogger(__name__)

FORMATS = ("colmap", "images", "tum")


def _partial(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def _check_out(out: Path, overwrite: bool) -> None:
    if out.is_file() or (out.is_dir() and any(out.iterdir()) and not overwrite):
        raise InputError(f"{out}: exists and is not an empty folder (remove it or choose another)")


def _commit(partial: Path, out: Path) -> None:
    """Rename the finished partial folder onto out (replacing an empty or old one)."""
    old = None
    if out.is_dir():
        if any(out.iterdir()):
            old = out.with_name(out.name + ".old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(out, old)
        else:
            out.rmdir()
    os.replace(partial, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_frames(video: Path, folder: Path, stride: int = 1) -> int:
    """Every `stride`-th frame of the video, named by its video index; the count."""
    if not video.is_file():
        raise InputError(f"{video}: missing (expected the inspection video)")
    count = 0
    for index, _, image in read_frames(video, stride):
        write_png(folder / frame_name(index), image)
        count += 1
    if not count:
        raise InputError(f"{video}: no frames could be decoded")
    return count


def cameras_txt(camera_json: Path) -> str:
    """A COLMAP cameras.txt holding the nominal camera of observed/camera.json as camera 1."""
    cam = read_camera(camera_json)
    params = " ".join(repr(float(p)) for p in cam.params)
    return (
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 1\n"
        f"1 {cam.model.name} {cam.width} {cam.height} {params}\n"
    )


def export_dataset(
    dataset: Path, fmt: str, out: Path, stride: int = 1, overwrite: bool = False
) -> Path:
    """Write `dataset` as `fmt` into `out`; returns out.

    images: out/images/<frame name>, every `stride`-th video frame, named by video index.
    colmap: those images and out/sparse/0/ with the nominal camera (cameras.txt, camera 1)
    and empty images.txt and points3D.txt. tum: out/trajectory.tum, the true trajectory.
    An existing non-empty out is refused unless `overwrite`.
    """
    dataset, out = Path(dataset), Path(out)
    if fmt not in FORMATS:
        raise InputError(f"unknown export format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if not isinstance(stride, int) or stride < 1:
        raise InputError(f"stride must be a positive whole number, got {stride!r}")
    if not dataset.is_dir():
        raise InputError(f"{dataset}: missing (expected a dataset folder)")
    observed = dataset / DATASET.observed
    if fmt == "tum":
        source = dataset / DATASET.truth / DATASET.trajectory
        if not source.is_file():
            raise InputError(
                f"{dataset}: no truth/trajectory.tum (only a simulated dataset has a true "
                "trajectory)"
            )
    elif not observed.is_dir():
        raise InputError(f"{dataset}: no observed/ folder (expected observed/video.mp4)")
    _check_out(out, overwrite)
    partial = _partial(out)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        if fmt == "tum":
            shutil.copyfile(source, partial / "trajectory.tum")
            log.info("export: %s → %s", source, out / "trajectory.tum")
        else:
            cameras = cameras_txt(observed / DATASET.camera) if fmt == "colmap" else None
            n = write_frames(observed / DATASET.video, partial / "images", stride)
            if cameras is not None:
                sparse = partial / "sparse" / "0"
                sparse.mkdir(parents=True)
                (sparse / "cameras.txt").write_text(cameras)
                (sparse / "images.txt").write_text(
                    "# Image list: none yet (poses unknown)\n# Number of images: 0\n"
                )
                (sparse / "points3D.txt").write_text("# 3D point list: none\n")
            log.info("export: %d frames (every %d) of %s into %s", n, stride, dataset, out)
        _commit(partial, out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return out
