"""The noise floor of the panorama metrics: the run's own unwrap and stitch stages, fed
with the true poses and the true surface instead of SfM's and the fit's.

That panorama has no geometric error, so what the displacement metrics measure on it is
what the matching against the truth atlas adds by itself (shading, specular walls, blur,
video compression). A run's displacement means little below its floor.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from formats.errors import BoreBenchError
from formats.files import read_json_object, write_json
from formats.layout import DATASET, RUN
from formats.names import frame_names

from .outputs import Panorama, read_panorama
from .truth import Truth

log = logging.getLogger(__name__)

# The run's files the floor replaces with the truth: poses and surface.
REPLACED = {"sparse": RUN.sparse, "fit": RUN.fit}


class FloorUnavailable(BoreBenchError):
    """The truth-pose panorama cannot be made for this dataset or run."""


def truth_fit(truth: Truth) -> dict:
    """fit.json content whose pipe model is the true centreline and size."""
    cl = truth.centreline
    model = {k: cl[k] for k in ("section", "s", "points", "tangents", "ups")}
    if cl["section"] == "round":
        sizes = np.asarray(cl["diameters"])
        model["radius"] = float(sizes[0]) / 2
    else:
        sizes = np.asarray(cl["widths"]) + np.asarray(cl["heights"])
        model.update(width=float(cl["widths"][0]), height=float(cl["heights"][0]))
    if np.ptp(sizes) > 1e-9 * sizes.max():
        raise FloorUnavailable("the pipe changes size (a reducer): one fitted size cannot hold it")
    return {"section": cl["section"], "sections": [], "centreline": model}


def truth_sparse(truth: Truth, images: Path, out: Path) -> Path:
    """The true model, holding only the frames the run's images hold."""
    import pycolmap

    have = set(frame_names(images))
    rec = pycolmap.Reconstruction(str(truth.root / DATASET.model))
    for im in list(rec.images.values()):
        if im.name not in have:
            rec.deregister_frame(im.frame_id)
    if not rec.num_reg_images():
        raise FloorUnavailable(f"{images}: none of the run's frames is in the true model")
    out.mkdir(parents=True, exist_ok=True)
    rec.write(str(out))
    return out


def _steps(run: Path):
    """The run's unwrap and stitch steps with the confs they ran with (keys added to a
    stage since take today's defaults, keys removed since are dropped)."""
    from pipeline.runner import plan

    record = read_json_object(run / RUN.run, "a run folder's run.json")
    try:
        steps = {s.name: s for s in plan(record.get("method", ""))}
    except BoreBenchError as exc:
        raise FloorUnavailable(str(exc)) from None
    if not {"unwrap", "stitch"} <= set(steps):
        raise FloorUnavailable(f"{run}: not a run with unwrap and stitch stages")
    ran = record.get("conf", {}).get("stages", {})
    out = []
    for name in ("unwrap", "stitch"):
        step = steps[name]
        known = {k: v for k, v in ran.get(name, {}).items() if k in step.module.Conf.model_fields}
        out.append(
            (step.module, step.module.Conf.model_validate({**step.conf.model_dump(), **known}))
        )
    return out


def truth_pose_panorama(truth: Truth, run: Path) -> Panorama:
    """RUN/floor/panorama.png from the true poses with the run's unwrap and stitch confs
    (resumes like any stage), loaded."""
    from pipeline.runner import run_stage

    steps = _steps(run)
    floor = run / "floor"
    floor.mkdir(exist_ok=True)
    if not (floor / RUN.fit).is_file():
        write_json(floor / RUN.fit, truth_fit(truth))
    made_here = set(REPLACED.values())
    for module, conf in steps:
        inputs = {
            key: (floor if where.name in made_here else run) / where.name
            for key, where in module.INPUTS.items()
        }
        if "images" in inputs and not (floor / RUN.sparse).is_dir():
            truth_sparse(truth, inputs["images"], floor / RUN.sparse)
        run_stage(module, conf, {k: p if p.exists() else None for k, p in inputs.items()}, floor)
        made_here |= set(module.OUTPUTS)
    log.info("floor: truth-pose panorama in %s", floor)
    return read_panorama(floor / RUN.panorama, floor / RUN.panorama_grid)
