"""Real image sets with known cameras, and how well a method's SfM finds those cameras
(`borebench check-real`).

An importer turns a folder into a `KnownSet`: the images, one camera, and every image's
true cam_from_world. `IMPORTERS` (detect, read), tried in order: Middlebury's
`*_par.txt` (a pinhole K per image), a COLMAP model (`sparse/0/` or `sparse/` beside
`images/`) and a TUM trajectory with a `camera.json` (formats/known_sets.py).

The check runs only the method's SfM step, with the photo preset its stage declares for
an unordered set (`PHOTO_PRESETS`: every pair matched), on the images as frames and the
set's camera as `camera.json`, then scores the registered cameras: centres after the
best Sim(3) (`metrics.cameras`), orientations after its rotation, registered fraction.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from formats.errors import InputError
from formats.files import read_json_object, write_json
from formats.images import common_size
from formats.known_sets import colmap_model_dir, find_trajectory, read_colmap_set, read_tum_set
from formats.layout import DATASET, RUN
from formats.middlebury import KnownView, find_par, read_middlebury
from formats.names import frame_index, frame_name
from formats.observed import write_camera

from .metrics.cameras import camera_errors

log = logging.getLogger(__name__)

CHECK = "check.json"


@dataclass(frozen=True)
class KnownSet:
    """Images with known cameras: one pinhole K for all, cam_from_world per image."""

    folder: Path
    kind: str
    source: Path  # the file the cameras come from
    units: str  # the unit of the true camera centres
    views: list[KnownView]
    size: tuple[int, int]  # width, height
    colmap_camera: dict[str, Any] | None = None  # where the set gives a COLMAP camera

    def camera(self) -> dict[str, Any]:
        """The set's camera as camera.json: the COLMAP camera it gives, or a PINHOLE from
        K (COLMAP puts the centre of the top-left pixel at (0.5, 0.5), OpenCV and
        Middlebury at (0, 0))."""
        if self.colmap_camera is not None:
            return self.colmap_camera
        K = self.views[0].K
        w, h = self.size
        return {
            "model": "PINHOLE",
            "width": w,
            "height": h,
            "params": [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5],
        }


def _read_middlebury(folder: Path) -> KnownSet:
    par = find_par(folder)
    views, size = read_middlebury(folder)
    K0 = views[0].K
    for v in views[1:]:
        if not np.allclose(v.K, K0, rtol=1e-9, atol=1e-9):
            raise InputError(
                f"{par}: {v.name} has another K than {views[0].name}; check-real takes one "
                "camera for all images"
            )
    return KnownSet(Path(folder), "middlebury", par, "m", views, size)


def _with_camera(folder: Path, kind: str, source: Path, units: str, views, camera) -> KnownSet:
    size = common_size(folder, [v.name for v in views], str(source))
    if size != (camera["width"], camera["height"]):
        raise InputError(
            f"{source}: the camera is {camera['width']}x{camera['height']}, the images "
            f"{size[0]}x{size[1]}"
        )
    return KnownSet(folder, kind, source, units, views, size, camera)


def _read_colmap(folder: Path) -> KnownSet:
    views, camera, model_dir = read_colmap_set(folder)
    return _with_camera(Path(folder), "colmap", model_dir, "model units", views, camera)


def _read_tum(folder: Path) -> KnownSet:
    views, camera, trajectory = read_tum_set(folder)
    return _with_camera(Path(folder), "tum", trajectory, "m", views, camera)


@dataclass(frozen=True)
class Importer:
    kind: str
    what: str  # what it reads, for the error when no importer applies
    detect: Callable[[Path], bool]
    read: Callable[[Path], KnownSet]


IMPORTERS = (
    Importer(
        "middlebury",
        "a Middlebury *_par.txt",
        lambda folder: any(folder.glob("*_par.txt")),
        _read_middlebury,
    ),
    Importer(
        "colmap",
        "a COLMAP model in sparse/0/ or sparse/ beside images/",
        lambda folder: colmap_model_dir(folder) is not None,
        _read_colmap,
    ),
    Importer(
        "tum",
        "a TUM trajectory (*.tum or groundtruth.txt) with camera.json",
        lambda folder: find_trajectory(folder) is not None,
        _read_tum,
    ),
)


def import_known(folder: Path) -> KnownSet:
    """The known-camera set of a folder, by the first importer that recognises it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    for importer in IMPORTERS:
        if importer.detect(folder):
            return importer.read(folder)
    reads = "; ".join(i.what for i in IMPORTERS)
    raise InputError(f"{folder}: no known cameras here (check-real reads {reads})")


def sfm_step(method: str) -> tuple[ModuleType, str, str]:
    """The method's SfM stage, its preset in the method and the photo preset for it."""
    from pipeline.runner import method_of, stage_module

    for step in method_of(method).steps:
        module = stage_module(step.stage)
        photo = getattr(module, "PHOTO_PRESETS", {}).get(step.preset)
        if photo:
            return module, step.preset, photo
    raise InputError(
        f"method {method}: no SfM step that check-real can run on photos (methods: "
        f"{', '.join(checkable_methods())})"
    )


def checkable_methods() -> list[str]:
    from pipeline.methods import METHODS
    from pipeline.runner import stage_module

    return sorted(
        name
        for name, m in METHODS.items()
        if any(s.preset in getattr(stage_module(s.stage), "PHOTO_PRESETS", {}) for s in m.steps)
    )


def _link(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def prepare(known: KnownSet, work: Path) -> tuple[Path, Path]:
    """The images as frames (`000000.png`… in the set's order) and camera.json."""
    shutil.rmtree(work, ignore_errors=True)
    frames = work / RUN.frames
    frames.mkdir(parents=True)
    for k, view in enumerate(known.views):
        _link(known.folder / view.name, frames / frame_name(k))
    camera = work / DATASET.camera
    write_camera(camera, known.camera())
    return frames, camera


def check_real(
    folder: Path, method: str, out: Path, changes: dict[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """Run the method's SfM step on a known-camera set into `out`, score its cameras and
    write `out/check.json` (SI: metres, radians, seconds); the same dict."""
    from pipeline.stage import with_changes

    known = import_known(folder)
    module, preset, photo = sfm_step(method)
    conf = module.confs[photo]
    changes = dict(changes or {})
    other = sorted(set(changes) - {module.NAME})
    if other:
        raise InputError(f"check-real {method}: runs only stage {module.NAME}, not {other[0]!r}")
    if module.NAME in changes:
        conf = with_changes(module, conf, changes[module.NAME], f"check-real {method}")
    out = Path(out)
    frames, camera = prepare(known, out / "input")
    inputs = {"frames": frames, "camera": camera, "mask": None, "video": None}
    log.info("check-real: %s (%s) on %d images", module.NAME, photo, len(known.views))
    t0 = time.perf_counter()
    module.main(conf, inputs, out)
    seconds = time.perf_counter() - t0
    result = score(known, estimated_poses(out / RUN.sfm / "model"))
    sfm_info = read_json_object(out / RUN.sfm_record, "the SfM stage's sfm.json")
    result.update(
        folder=str(known.folder),
        cameras={"kind": known.kind, "file": str(known.source), "units": known.units},
        method=method,
        stage=module.NAME,
        preset=photo,
        method_preset=preset,
        conf=conf.model_dump(mode="json"),
        time_s=seconds,
        sfm={k: sfm_info.get(k) for k in ("models", "points", "timings_s", "mapper")},
    )
    write_json(out / CHECK, result)
    return result


def estimated_poses(model: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """cam_from_world (R, t) of each registered image by index; none where the SfM step
    built no model (it leaves the folder empty), which scores as nothing registered."""
    import pycolmap

    est: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    if not model.is_dir() or not any(model.iterdir()):
        log.warning("check-real: %s holds no model; nothing registered", model)
        return est
    for image in pycolmap.Reconstruction(str(model)).images.values():
        if image.has_pose:
            pose = image.cam_from_world().matrix()
            est[frame_index(image.name)] = (pose[:, :3], pose[:, 3])
    return est


def score(known: KnownSet, est: dict[int, tuple[np.ndarray, np.ndarray]]) -> dict[str, Any]:
    """The registered fraction and, with three cameras or more, the centre and rotation
    errors of the estimated cam_from_world poses (image index → R, t)."""
    n = len(known.views)
    ks = sorted(est)
    out: dict[str, Any] = {
        "images": n,
        "registered": len(ks),
        "registered_fraction": len(ks) / n,
        "unregistered": [v.name for k, v in enumerate(known.views) if k not in est],
        "centre_rmse_m": None,
        "centre_max_m": None,
        "rotation_error_median_rad": None,
        "rotation_error_max_rad": None,
        "sim3_scale": None,
        "rotation_alignment": None,
        "per_image": [],
    }
    if len(ks) < 3:
        return out
    errs = camera_errors(
        np.array([est[k][0] for k in ks]),
        np.array([est[k][1] for k in ks]),
        np.array([known.views[k].R for k in ks]),
        np.array([known.views[k].t for k in ks]),
    )
    out.update(
        centre_rmse_m=errs.centre_rmse,
        centre_max_m=float(errs.centre.max()),
        rotation_error_median_rad=float(np.median(errs.rotation)),
        rotation_error_max_rad=float(errs.rotation.max()),
        sim3_scale=errs.alignment.scale,
        rotation_alignment=errs.rotation_alignment,
        per_image=[
            {
                "name": known.views[k].name,
                "centre_error_m": float(c),
                "rotation_error_rad": float(r),
            }
            for k, c, r in zip(ks, errs.centre, errs.rotation, strict=True)
        ],
    )
    return out
