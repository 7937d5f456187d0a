"""Stage: the secondary fit of 001 — sections one size long with the known size fixed.

Cylinders (round) or cuboids (box sections) are fitted robustly to the scaled SfM points
in consecutive slices along the camera path, each starting from its neighbour, so the
sections follow bends. Their chain is the pipe model the unwrapping projects onto.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from .fileio import InputError, write_json
from .fitting import extend_path, fit_sections, free_size_sections, smooth_path
from .observed import load_inspection
from .pipe_model import PipeModel
from .scale import camera_path_points, model_points
from .stage import is_done, mark_done, stage_key

log = logging.getLogger(__name__)

NAME = "fit"
confs: dict[str, dict[str, Any]] = {
    # ahead_sizes: how far past the last camera the wall is fitted (it is seen ahead).
    "one-diameter": {
        "slice_sizes": 1.0,
        "min_points": 30,
        "spacing_sizes": 0.05,
        "ahead_sizes": 6.0,
    },
}


def image_up(rec: pycolmap.Reconstruction) -> np.ndarray:
    """The first camera's image-up direction (-y of the camera) in the model frame."""
    first = min((rec.images[i] for i in rec.reg_image_ids()), key=lambda im: im.name)
    return -first.cam_from_world().rotation.matrix()[1]


def measured_sizes(
    pts: np.ndarray, path, section: str, size: float, conf: dict[str, Any]
) -> list[dict[str, Any]]:
    """Centre and size (diameter, or the larger side of a box) of free-size section fits."""
    found, sizes = free_size_sections(
        pts, path, section, size, conf["slice_sizes"], conf["min_points"]
    )
    pairs = zip(found, sizes, strict=True)
    return [{"centre": f.centre.tolist(), "size_m": float(z)} for f, z in pairs]


def main(conf: dict[str, Any], sparse: Path, inspection_json: Path, out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    fit_json = out_dir / "fit.json"
    key = stage_key(NAME, conf, {"sparse": sparse, "inspection": inspection_json})
    if is_done(out_dir, NAME, key):
        return fit_json
    insp = load_inspection(inspection_json)
    rec = pycolmap.Reconstruction(str(sparse))
    pts, centres = model_points(rec), camera_path_points(rec)
    if len(centres) < 2:
        raise InputError(f"{sparse}: fewer than 2 registered cameras to follow")
    path = extend_path(
        smooth_path(centres, spacing=insp.size / 2),
        before=insp.size,
        after=conf["ahead_sizes"] * insp.size,
    )
    size = (
        {"radius": insp.diameter / 2}
        if insp.section == "round"
        else {"width": insp.width, "height": insp.height}
    )
    sections = fit_sections(
        pts,
        path,
        insp.section,
        conf["slice_sizes"] * insp.size,
        up_hint=image_up(rec),
        min_points=conf["min_points"],
        **size,
    )
    if not sections:
        raise InputError(f"{sparse}: no section could be fitted to {len(pts)} points")
    measured = measured_sizes(pts, path, insp.section, insp.size, conf)
    spacing = conf["spacing_sizes"] * insp.size
    model = PipeModel.from_sections(sections, image_up(rec), spacing)
    # Reach from behind the first camera to the wall the last one sees ahead of it.
    before, after = model.beyond_ends(centres)
    model = model.extended(before + insp.size, after + conf["ahead_sizes"] * insp.size, spacing)
    write_json(
        fit_json,
        {
            "section": insp.section,
            "size_m": size,
            "slice_length_m": conf["slice_sizes"] * insp.size,
            "sections": [s.to_json() for s in sections],
            # Free-size fits of the same slices: the pipe's size as the model measures it.
            "measured_sections": measured,
            "centreline": model.to_json(),
        },
    )
    log.info(
        "fit: %d sections, median rms %.3g mm",
        len(sections),
        1e3 * float(np.median([s.rms for s in sections])),
    )
    mark_done(out_dir, NAME, key, {"sections": len(sections)})
    return fit_json
