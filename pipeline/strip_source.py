"""The strips of an unwrap plan (`unwrap.json`), made from a run's files: its frames
(`sfm/images`), model (`sparse`), fit and frame mask. Shared by the unwrap stage (which
may write them) and the stitch stage (which blends them); the math is in strips.py."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from formats.errors import InputError
from formats.files import read_json_object
from formats.images import read_png, read_rgba

from .colmap_model import read_model, registered_images
from .pipe_model import PipeModel
from .strips import StripMaker


def strip_source(
    plan: dict, inputs: dict[str, Path | None], where: Path | str
) -> Callable[[dict], np.ndarray]:
    """A function making the RGBA strip of one of the plan's records; a record whose
    frame is not in the model is refused (`where`: the plan's file, for the message)."""
    rec = read_model(inputs["sparse"])
    poses = {im.name: im.cam_from_world().matrix() for im in registered_images(rec)}
    missing = [r["name"] for r in plan["strips"] if r["name"] not in poses]
    if missing:
        raise InputError(f"{where}: strips: {missing[:3]} not registered in {inputs['sparse']}")
    fit = read_json_object(inputs["fit"], "a fit.json written by the fit stage")
    mask = read_png(inputs["mask"]) if inputs.get("mask") is not None else None
    maker = StripMaker.from_plan(
        plan, PipeModel.from_json(fit["centreline"]), next(iter(rec.cameras.values())), mask
    )

    def make(r: dict) -> np.ndarray:
        image = read_rgba(inputs["images"] / r["name"])
        return maker.strip(image, poses[r["name"]], (r["row0"], r["row1"]))

    return make
