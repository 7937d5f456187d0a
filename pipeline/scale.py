"""Stage: metric scale from the known pipe size (001: known diameter / fitted diameter).

SfM has no scale. Sections about one diameter long are fitted along the camera path
with a free size; the scale is the known size over their median fitted size. The scaled
model (metres) is written to `sparse/`.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from .fileio import InputError, write_json
from .fitting import fit_sections, smooth_path
from .observed import load_inspection
from .stage import is_done, mark_done, stage_key

log = logging.getLogger(__name__)

NAME = "scale"
confs: dict[str, dict[str, Any]] = {"known-size": {"slice_sizes": 1.0, "min_points": 30}}


def camera_path_points(rec: pycolmap.Reconstruction) -> np.ndarray:
    """Camera centres in frame order (names sort by video index)."""
    images = sorted((rec.images[i] for i in rec.reg_image_ids()), key=lambda im: im.name)
    return np.array([im.projection_center() for im in images])


def model_points(rec: pycolmap.Reconstruction) -> np.ndarray:
    return np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3)


def measure_scale(rec: pycolmap.Reconstruction, section: str, size: float, conf: dict) -> dict:
    """Known size over fitted size, from free-size fits of about one size long each."""
    pts, centres = model_points(rec), camera_path_points(rec)
    if len(pts) < conf["min_points"] or len(centres) < 2:
        raise InputError(f"too few points ({len(pts)}) or cameras ({len(centres)}) to fit")
    # First guess of the size in model units: twice the median point-to-path distance.
    rough = smooth_path(centres, spacing=max(1e-12, np.ptp(centres, 0).max() / 50))
    s_pts = rough.project(pts)
    near = np.stack([np.interp(s_pts, rough.s, rough.points[:, k]) for k in range(3)], 1)
    guess = 2 * float(np.median(np.linalg.norm(pts - near, axis=1)))
    path = smooth_path(centres, spacing=guess / 2)
    kwargs = {"radius": guess / 2} if section == "round" else {"width": guess, "height": guess}
    sections = fit_sections(
        pts,
        path,
        section,
        conf["slice_sizes"] * guess,
        free_radius=True,
        min_points=conf["min_points"],
        **kwargs,
    )
    if not sections:
        raise InputError("no section of the SfM points could be fitted for scale")
    fitted = np.array(
        [2 * s.radius if section == "round" else max(s.width, s.height) for s in sections]
    )
    weights = np.array([s.n_points for s in sections], float)
    order = np.argsort(fitted)
    cum = np.cumsum(weights[order]) / weights.sum()
    median = float(fitted[order][np.searchsorted(cum, 0.5)])  # weighted median
    return {
        "scale": size / median,
        "fitted_size_model_units": median,
        "known_size_m": size,
        "sections": len(sections),
        "spread": float(np.std(fitted) / median),
        # Each free-size section, in model units, for whoever wants to check the sizes.
        "section_sizes_model_units": fitted.tolist(),
        "section_centres_model_units": [sec.centre.tolist() for sec in sections],
        "section_axes": [sec.axis.tolist() for sec in sections],
    }


def main(conf: dict[str, Any], model_dir: Path, inspection_json: Path, out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    sparse = out_dir / "sparse"
    key = stage_key(NAME, conf, {"model": model_dir, "inspection": inspection_json})
    if is_done(out_dir, NAME, key):
        return sparse
    inspection = load_inspection(inspection_json)
    rec = pycolmap.Reconstruction(str(model_dir))
    info = measure_scale(rec, inspection.section, inspection.size, conf)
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
    mark_done(out_dir, NAME, key, {"scale": info["scale"]})
    return sparse
