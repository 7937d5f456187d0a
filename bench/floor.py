"""The noise floor of the panorama metrics: the run's own unwrap and stitch stages, fed
with the true poses and the true surface instead of SfM's and the fit's.

That panorama has no geometric error, so what the displacement metrics measure on it is
what the matching against the truth atlas adds by itself (shading, specular walls, blur,
video compression). A run's displacement means little below its floor.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from .truth import Truth

log = logging.getLogger(__name__)


class FloorUnavailable(Exception):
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


def truth_sparse(truth: Truth, frames: Path, out: Path) -> Path:
    """The true model, holding only the frames the run extracted."""
    import pycolmap

    have = {p.name for p in frames.glob("*.png")}
    rec = pycolmap.Reconstruction(str(truth.root / "model"))
    for im in list(rec.images.values()):
        if im.name not in have:
            rec.deregister_frame(im.frame_id)
    if not rec.num_reg_images():
        raise FloorUnavailable(f"{frames}: none of the run's frames is in the true model")
    out.mkdir(parents=True, exist_ok=True)
    rec.write(str(out))
    return out


def truth_pose_panorama(truth: Truth, run: Path) -> Path:
    """Make RUN/floor/panorama.png from the true poses with the run's unwrap and stitch
    confs; resumes like any stage. Returns the floor run folder."""
    from pipeline import stitch, unwrap
    from pipeline.fileio import write_json
    from pipeline.runner import METHODS

    run_json = json.loads((run / "run.json").read_text())
    method = METHODS.get(run_json.get("method"), {}).get("stages", {})
    if not {"unwrap", "stitch"} <= set(method) or not (run / "frames").is_dir():
        raise FloorUnavailable(f"{run}: not a run with frames, unwrap and stitch stages")
    # The run's own confs; keys added to the method since it ran take today's defaults.
    ran = run_json.get("conf", {}).get("stages", {})
    stages = {k: {**method[k], **ran.get(k, {})} for k in ("unwrap", "stitch")}
    out = run / "floor"
    out.mkdir(exist_ok=True)
    fit_json = out / "fit.json"
    if not fit_json.is_file():
        write_json(fit_json, truth_fit(truth))
    sparse = out / "sparse"
    if not sparse.is_dir():
        truth_sparse(truth, run / "frames", sparse)
    unwrap.main(stages["unwrap"], run / "frames", sparse, fit_json, out)
    stitch.main(stages["stitch"], out / "unwrap", out)
    log.info("floor: truth-pose panorama in %s", out)
    return out
