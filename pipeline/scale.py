"""Stage: metric scale from the known pipe size (001: known diameter / fitted diameter).

SfM has no scale. Sections about one diameter long are fitted along the camera path
with a free size; the scale is the known size over their median fitted size (001). The
known size is inspection.json's nominal one, or with `size_from = "laser"` the median
diameter of the laser rings the probe measured (profiles_cam.npz, metres by
triangulation): a scale with no diameter given. A
monocular reconstruction moving forward down a pipe also drifts in scale (the copper
preset's drifted by ±8 % over 754 mm), so with `local` the scale follows the pipe: each
section's known/fitted ratio, smoothed over neighbouring sections, rescales the model
piece by piece along the camera path. The scaled model (metres) goes to `sparse/`.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

import numpy as np
import pycolmap
from pydantic import Field

from formats.errors import InputError
from formats.files import write_json
from formats.layout import DATASET, RUN
from formats.observed import read_inspection

from .colmap_model import camera_centres, model_points, read_model
from .fitting import Path3, extend_path, free_size_sections, smooth_path
from .stage import Observed, Produced, StageConf

log = logging.getLogger(__name__)

NAME = "scale"
INPUTS = {
    "model": Produced(f"{RUN.sfm}/model"),
    "inspection": Observed(DATASET.inspection),
    "laser_rings": Produced("profiles_cam.npz", optional=True),
}
OUTPUTS = (RUN.sparse, "scale.json")


class Conf(StageConf):
    """slice_sizes: length of each free-size section, in pipe sizes; local: follow the
    scale along the pipe, smoothed over smooth_sections sections; entry_sizes: where
    inspection.json says the pipe changes size (`reduces_to`), the known size is the
    entry's, so only sections within this many sizes of the path's start count."""

    slice_sizes: float = Field(1.0, gt=0)
    size_from: Literal["inspection", "laser"] = "inspection"
    min_points: int = Field(30, ge=3)
    local: bool = False
    smooth_sections: int = Field(5, ge=1)
    entry_sizes: float = Field(2.5, gt=0)


confs = {"known-size": Conf()}
confs["known-size-local"] = confs["known-size"].model_copy(update={"local": True})
confs["laser-size"] = confs["known-size"].model_copy(update={"size_from": "laser"})


def measure_scale(
    rec: pycolmap.Reconstruction,
    section: str,
    size: float,
    conf: Conf,
    entry_only: bool = False,
    aspect: float = 1.0,
) -> dict:
    """Known size over fitted size, from free-size fits of about one size long each
    (with `entry_only`, those within conf.entry_sizes sizes of the path's start; a box of
    the known `aspect`, smaller side over larger, its larger side the size)."""
    pts, centres = model_points(rec), camera_centres(rec)
    if len(pts) < conf.min_points or len(centres) < 2:
        raise InputError(f"too few points ({len(pts)}) or cameras ({len(centres)}) to fit")
    # First guess of the size in model units: twice the median point-to-path distance.
    rough = smooth_path(centres, spacing=max(1e-12, np.ptp(centres, 0).max() / 50))
    s_pts = rough.project(pts)
    near = np.stack([np.interp(s_pts, rough.s, rough.points[:, k]) for k in range(3)], 1)
    guess = 2 * float(np.median(np.linalg.norm(pts - near, axis=1)))
    # Continued past the ends: the wall ahead of the last camera is seen, and fitted too.
    path = extend_path(smooth_path(centres, spacing=guess / 2), before=guess, after=6 * guess)
    sections, fitted = free_size_sections(
        pts, path, section, guess, conf.slice_sizes, conf.min_points, aspect
    )
    if sections and entry_only:
        along = path.project(np.array([sec.centre for sec in sections]))
        near = along <= along.min() + conf.entry_sizes * guess
        sections, fitted = [s for s, k in zip(sections, near, strict=True) if k], fitted[near]
    if not sections:
        raise InputError("no section of the SfM points could be fitted for scale")
    weights = np.array([s.n_points for s in sections], float)
    order = np.argsort(fitted)
    cum = np.cumsum(weights[order]) / weights.sum()
    median = float(fitted[order][np.searchsorted(cum, 0.5)])  # weighted median
    along = path.project(np.array([sec.centre for sec in sections]))
    return {
        "scale": size / median,
        "section_path_s_model_units": along.tolist(),
        "path_points_model_units": path.points.tolist(),
        "fitted_size_model_units": median,
        "known_size_m": size,
        "sections": len(sections),
        "entry_only": entry_only,
        "spread": float(np.std(fitted) / median),
        # Each free-size section, in model units, for whoever wants to check the sizes.
        "section_sizes_model_units": fitted.tolist(),
        "section_centres_model_units": [sec.centre.tolist() for sec in sections],
        "section_axes": [sec.axis.tolist() for sec in sections],
    }


def local_scales(info: dict, smooth: int) -> tuple[np.ndarray, np.ndarray]:
    """(path s, scale) samples: known/fitted per section, running median of `smooth`."""
    s = np.array(info["section_path_s_model_units"])
    k = info["known_size_m"] / np.array(info["section_sizes_model_units"])
    order = np.argsort(s)
    s, k = s[order], k[order]
    half = smooth // 2
    k = np.array([np.median(k[max(0, i - half) : i + half + 1]) for i in range(len(k))])
    # A section that fitted badly must not bend the model: stay near the global scale.
    k = np.clip(k, 0.7 * info["scale"], 1.3 * info["scale"])
    return s, k


def rescale_along_path(rec: pycolmap.Reconstruction, path: Path3, s_k: np.ndarray, k: np.ndarray):
    """Scale the model piecewise along the path: each point keeps its place across the
    path, scaled by the local factor, and the path itself is stretched by it."""
    mid = 0.5 * (path.s[1:] + path.s[:-1])
    new_path = np.concatenate(
        [
            path.points[:1],
            path.points[0]
            + np.cumsum(np.interp(mid, s_k, k)[:, None] * np.diff(path.points, axis=0), axis=0),
        ]
    )

    def moved(x: np.ndarray) -> np.ndarray:
        sigma = path.project(x)
        base = np.stack([np.interp(sigma, path.s, path.points[:, j]) for j in range(3)], 1)
        new_base = np.stack([np.interp(sigma, path.s, new_path[:, j]) for j in range(3)], 1)
        return new_base + np.interp(sigma, s_k, k)[:, None] * (x - base)

    ids = list(rec.points3D)
    if ids:
        xyz = moved(np.array([rec.points3D[i].xyz for i in ids]))
        for i, p in zip(ids, xyz, strict=True):
            rec.points3D[i].xyz = p
    for fid in rec.reg_frame_ids():
        frame = rec.frame(fid)
        rig_from_world = frame.rig_from_world
        rot = rig_from_world.rotation.matrix()
        centre = -rot.T @ rig_from_world.translation
        new_centre = moved(centre[None])[0]
        frame.rig_from_world = pycolmap.Rigid3d(rig_from_world.rotation, -rot @ new_centre)


def laser_ring_diameter(path: Path | None) -> tuple[float, str]:
    """The median diameter (m) of the usable laser rings, and where it came from."""
    if path is None:
        raise InputError("scale: size_from = 'laser' needs the laser rings (profiles_cam.npz)")
    with np.load(path) as data:
        usable, diameter = data["usable"].astype(bool), data["diameter_plane"]
    ok = usable & np.isfinite(diameter)
    if not ok.any():
        raise InputError(f"{path}: no usable laser ring to take the pipe's size from")
    return float(np.median(diameter[ok])), f"laser rings ({int(ok.sum())}, median)"


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    sparse = out_dir / RUN.sparse
    inspection = read_inspection(inputs["inspection"])
    rec = read_model(inputs["model"])
    size, source = inspection.size, "inspection.json (nominal)"
    if conf.size_from == "laser":
        size, source = laser_ring_diameter(inputs.get("laser_rings"))
    info = measure_scale(
        rec, inspection.section, size, conf, inspection.changes_size, inspection.aspect
    )
    info["known_size_from"] = source
    if conf.local and info["sections"] >= 3:
        s_k, k = local_scales(info, conf.smooth_sections)
        path = Path3(
            np.array(info["path_points_model_units"]),
            Path3.through(np.array(info["path_points_model_units"])).s,
        )
        rescale_along_path(rec, path, s_k, k)
        info["local_scale"] = {"path_s_model_units": s_k.tolist(), "scale": k.tolist()}
    else:
        rec.transform(pycolmap.Sim3d(info["scale"], pycolmap.Rotation3d(), np.zeros(3)))
    sparse.mkdir(parents=True, exist_ok=True)
    rec.write(str(sparse))
    write_json(out_dir / "scale.json", info)
    log.info(
        "scale: %.6g m per model unit from %d sections (spread %.1f %%)",
        info["scale"],
        info["sections"],
        100 * info["spread"],
    )
    return sparse
