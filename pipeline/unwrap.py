"""Stage: the plan of the DIBR unwrapping of every registered frame onto the fitted pipe
(001, section 4): which rows of the panorama's (s, θ) grid each frame's strip covers.

A strip runs from the camera's own cross-section to `ahead` in front of it (100 mm in
001 at 15-20 mm bore: six diameters by default); how strips are made and weighted is in
`strips.py`. The stitch stage makes each strip from its frame as it blends it, so no
strip image makes a round trip through a file; `write_strips` also writes them here as
RGBA PNGs (`unwrap/NNNNNN.png`, the weight in alpha as 001 keeps it in the transparency
layer), for looking at.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Literal

from pydantic import Field

from formats.files import read_json_object, write_json
from formats.images import write_png
from formats.layout import RUN
from formats.threads import ordered_map

from .colmap_model import read_model, registered_images
from .pipe_model import PipeModel
from .stage import Produced, StageConf
from .strip_source import strip_source
from .strips import strip_rows

log = logging.getLogger(__name__)

NAME = "unwrap"
INPUTS = {
    "images": Produced(f"{RUN.sfm}/images"),
    "mask": Produced(RUN.frames_mask, optional=True),
    "sparse": Produced(RUN.sparse),
    "fit": Produced(RUN.fit),
}
OUTPUTS = ("unwrap.json", "unwrap")
STRIPS = "unwrap"  # the folder of strip images, when written


class Conf(StageConf):
    """ahead_sizes / near_sizes: where a strip ends and starts, in pipe sizes from the
    camera's cross-section; px_per_mm of the strips and panorama; grid_step: the
    projection is computed every grid_step pixels and interpolated (it is smooth);
    weight / weight_peak: see strips.py; write_strips: also write every strip as a PNG."""

    ahead_sizes: float = Field(6.0, gt=0)
    near_sizes: float = 0.0
    px_per_mm: float = Field(10.0, gt=0)
    grid_step: int = Field(4, ge=1)
    weight: Literal["strip", "image"] = "strip"
    weight_peak: float = Field(0.5, gt=0, lt=1)
    write_strips: bool = False


confs = {"paper": Conf()}
confs["paper-strips"] = confs["paper"].model_copy(update={"write_strips": True})


def pipe_size(model: PipeModel) -> float:
    """The pipe's size: its diameter, or a box's larger side."""
    return 2 * model.radius if model.section == "round" else max(model.width, model.height)


def plan_strips(conf: Conf, model: PipeModel, images: list) -> list[dict]:
    """Each registered frame's strip: its name, its camera's s and rows [row0, row1)."""
    px = conf.px_per_mm * 1e3
    size = pipe_size(model)
    out = []
    for im in images:
        s_cam = float(model.project(im.projection_center()[None])[0])
        rows = strip_rows(s_cam, conf.near_sizes * size, conf.ahead_sizes * size, px)
        rows = (max(rows[0], 0), min(rows[1], int(model.length * px)))
        if rows[1] > rows[0]:
            out.append({"name": im.name, "s_camera_m": s_cam, "row0": rows[0], "row1": rows[1]})
    return out


def write_strip_images(plan: dict, inputs: dict[str, Path | None], folder: Path) -> None:
    """Every planned strip as an RGBA PNG in `folder` (on every core: decoding, remapping
    and encoding release the GIL)."""
    make = strip_source(plan, inputs, folder.parent / OUTPUTS[0])

    def one(rec: dict) -> None:
        write_png(folder / rec["name"], make(rec))

    for _ in ordered_map(one, plan["strips"]):
        pass


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    fit = read_json_object(inputs["fit"], "a fit.json written by the fit stage")
    model = PipeModel.from_json(fit["centreline"])
    rec = read_model(inputs["sparse"])
    px = conf.px_per_mm * 1e3
    plan = {
        "px_per_m": px,
        "width_px": int(round(model.perimeter * px)),
        "perimeter_m": model.perimeter,
        "length_m": model.length,
        "section": model.section,
        "grid_step": conf.grid_step,
        "weight": conf.weight,
        "weight_peak": conf.weight_peak,
        "strip_images": STRIPS if conf.write_strips else None,
        "strips": plan_strips(conf, model, registered_images(rec)),
    }
    strips_dir = out_dir / STRIPS
    shutil.rmtree(strips_dir, ignore_errors=True)
    if conf.write_strips:
        strips_dir.mkdir(parents=True)
        write_strip_images(plan, inputs, strips_dir)
    path = out_dir / OUTPUTS[0]
    write_json(path, plan)
    log.info(
        "unwrap: %d strips %d px around at %.3g px/mm",
        len(plan["strips"]),
        plan["width_px"],
        px / 1e3,
    )
    return path
