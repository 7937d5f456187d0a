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
from pydantic import Field

from formats.errors import InputError
from formats.files import write_json
from formats.layout import DATASET, RUN
from formats.observed import read_inspection

from .colmap_model import camera_centres, first_image_up, model_points, read_model
from .fitting import extend_path, fit_sections, free_size_sections, smooth_path
from .pipe_model import PipeModel
from .stage import Observed, Produced, StageConf

log = logging.getLogger(__name__)

NAME = "fit"
INPUTS = {"sparse": Produced(RUN.sparse), "inspection": Observed(DATASET.inspection)}
OUTPUTS = (RUN.fit,)


class Conf(StageConf):
    """slice_sizes: section length in pipe sizes; spacing_sizes: the pipe model's sample
    spacing; ahead_sizes: how far past the last camera the wall is fitted (it is seen
    ahead)."""

    slice_sizes: float = Field(1.0, gt=0)
    min_points: int = Field(30, ge=3)
    spacing_sizes: float = Field(0.05, gt=0)
    ahead_sizes: float = Field(6.0, ge=0)


confs = {"one-diameter": Conf()}


def measured_sizes(
    pts: np.ndarray, path, section: str, size: float, conf: Conf, aspect: float = 1.0
) -> list[dict[str, Any]]:
    """Centre and size (diameter, or the larger side of a box of the known `aspect`) of
    free-size section fits."""
    found, sizes = free_size_sections(
        pts, path, section, size, conf.slice_sizes, conf.min_points, aspect
    )
    pairs = zip(found, sizes, strict=True)
    return [{"centre": f.centre.tolist(), "size_m": float(z)} for f, z in pairs]


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    fit_json = Path(out_dir) / RUN.fit
    sparse = inputs["sparse"]
    insp = read_inspection(inputs["inspection"])
    rec = read_model(sparse)
    pts, centres = model_points(rec), camera_centres(rec)
    if len(centres) < 2:
        raise InputError(f"{sparse}: fewer than 2 registered cameras to follow")
    path = extend_path(
        smooth_path(centres, spacing=insp.size / 2),
        before=insp.size,
        after=conf.ahead_sizes * insp.size,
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
        conf.slice_sizes * insp.size,
        up_hint=first_image_up(rec),
        min_points=conf.min_points,
        **size,
    )
    if not sections:
        raise InputError(f"{sparse}: no section could be fitted to {len(pts)} points")
    measured = measured_sizes(pts, path, insp.section, insp.size, conf, insp.aspect)
    spacing = conf.spacing_sizes * insp.size
    model = PipeModel.from_sections(sections, first_image_up(rec), spacing)
    # Reach from behind the first camera to the wall the last one sees ahead of it.
    before, after = model.beyond_ends(centres)
    model = model.extended(before + insp.size, after + conf.ahead_sizes * insp.size, spacing)
    write_json(
        fit_json,
        {
            "section": insp.section,
            "size_m": size,
            "slice_length_m": conf.slice_sizes * insp.size,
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
    return fit_json
