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

from pipeline.fileio import InputError

log = logging.getLogger(__name__)

FORMATS = ("colmap", "images", "tum")


class ExportError(InputError):
    """A dataset or request that cannot be exported; one line naming the file."""


def _partial(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def _check_out(out: Path, overwrite: bool) -> None:
    if out.is_file() or (out.is_dir() and any(out.iterdir()) and not overwrite):
        raise ExportError(f"{out}: exists and is not an empty folder (remove it or choose another)")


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
    """Every `stride`-th frame of the video as folder/%06d.png (the video index); the count."""
    import av
    import cv2

    if not video.is_file():
        raise ExportError(f"{video}: missing (expected the inspection video)")
    folder.mkdir(parents=True, exist_ok=True)
    count = 0
    try:
        with av.open(str(video)) as container:
            for index, frame in enumerate(container.decode(video=0)):
                if index % stride:
                    continue
                bgr = frame.to_ndarray(format="bgr24")
                if not cv2.imwrite(str(folder / f"{index:06d}.png"), bgr):
                    raise ExportError(f"{folder}: could not write {index:06d}.png")
                count += 1
    except (av.error.FFmpegError, OSError) as exc:
        raise ExportError(f"{video}: not a readable video ({type(exc).__name__})") from None
    if not count:
        raise ExportError(f"{video}: no frames could be decoded")
    return count


def cameras_txt(camera_json: Path) -> str:
    """A COLMAP cameras.txt holding the nominal camera of observed/camera.json as camera 1."""
    from pipeline.observed import load_camera

    try:
        cam = load_camera(camera_json)
    except InputError as exc:
        raise ExportError(str(exc)) from None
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

    images: out/images/%06d.png, every `stride`-th video frame, named by video index.
    colmap: those images and out/sparse/0/ with the nominal camera (cameras.txt, camera 1)
    and empty images.txt and points3D.txt. tum: out/trajectory.tum, the true trajectory.
    An existing non-empty out is refused unless `overwrite`.
    """
    dataset, out = Path(dataset), Path(out)
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if not isinstance(stride, int) or stride < 1:
        raise ExportError(f"stride must be a positive whole number, got {stride!r}")
    if not dataset.is_dir():
        raise ExportError(f"{dataset}: missing (expected a dataset folder)")
    observed = dataset / "observed"
    if fmt == "tum":
        source = dataset / "truth" / "trajectory.tum"
        if not source.is_file():
            raise ExportError(
                f"{dataset}: no truth/trajectory.tum (only a simulated dataset has a true "
                "trajectory)"
            )
    elif not observed.is_dir():
        raise ExportError(f"{dataset}: no observed/ folder (expected observed/video.mp4)")
    _check_out(out, overwrite)
    partial = _partial(out)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        if fmt == "tum":
            shutil.copyfile(source, partial / "trajectory.tum")
            log.info("export: %s → %s", source, out / "trajectory.tum")
        else:
            cameras = cameras_txt(observed / "camera.json") if fmt == "colmap" else None
            n = write_frames(observed / "video.mp4", partial / "images", stride)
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
