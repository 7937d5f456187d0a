"""Stage: the peer, `pycolmap.panorama` (COLMAP's panorama SfM example), on our frames.

It renders its own virtual views of each panorama (12 overlapping ones by default),
extracts, matches sequentially with rig verification and maps, then converts the model
back to one EQUIRECTANGULAR image per panorama. That model is copied to `sfm/model`
and described in `sfm.json` exactly as the rig SfM stage does, so the rest of the chain
and the bench treat both alike.
"""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path
from typing import Any, Literal

import pycolmap

from formats.errors import InputError
from formats.files import write_json
from formats.layout import RUN
from formats.names import frame_names

from .colmap_model import read_model
from .stage import Produced, StageConf

log = logging.getLogger(__name__)

NAME = "sfm"
INPUTS = {"frames": Produced(RUN.frames)}
OUTPUTS = (f"{RUN.sfm}/model", RUN.sfm_record)


class Conf(StageConf):
    """render: pycolmap.panorama's virtual views (perspective_overlapping: 12,
    perspective_non_overlapping: 4); matcher and mapper as pycolmap.panorama names them."""

    render: Literal["perspective_overlapping", "perspective_non_overlapping", "spherical"] = (
        "perspective_overlapping"
    )
    matcher: Literal["sequential", "exhaustive", "vocabtree", "spatial"] = "sequential"
    mapper: Literal["incremental", "global"] = "incremental"


confs = {"overlapping-sequential-incremental": Conf()}


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    from pycolmap import panorama

    out_dir = Path(out_dir)
    model_dir = out_dir / RUN.sfm / "model"
    frames = inputs["frames"]
    names = frame_names(frames)
    if len(names) < 3:
        raise InputError(f"{frames}: {len(names)} panorama(s); SfM needs at least 3")
    work = out_dir / RUN.sfm
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    options = panorama.PanoramaReconstructionOptions(
        matcher=panorama.Matcher(conf.matcher),
        mapper=panorama.Mapper(conf.mapper),
        render_type=panorama.PanoRenderType(conf.render),
        random_seed=0,
        use_gpu=pycolmap.has_cuda,
        show_progress=False,
    )
    t0 = time.perf_counter()
    models = panorama.reconstruct(frames, work, options)
    elapsed = time.perf_counter() - t0
    sizes = sorted((r.num_reg_frames() for r in models.values()), reverse=True)
    record: dict[str, Any] = {
        "frames": len(names),
        "models": sizes,
        "timings_s": {"total": elapsed},
        "mapper": conf.mapper,
        "peer": "pycolmap.panorama " + pycolmap.__version__,
    }
    if not models:
        record.update(registered=[], registered_fraction=0.0)
        write_json(out_dir / RUN.sfm_record, record)
        model_dir.mkdir()
        return model_dir
    best = max(models, key=lambda i: models[i].num_reg_frames())
    shutil.copytree(work / "sparse_equirectangular" / str(best), model_dir)
    model = read_model(model_dir)
    registered = sorted(model.images[i].name for i in model.reg_image_ids())
    record.update(
        registered=registered,
        registered_fraction=len(registered) / len(names),
        points=model.num_points3D(),
    )
    write_json(out_dir / RUN.sfm_record, record)
    log.info("sfm (pycolmap.panorama): %d of %d panoramas registered", len(registered), len(names))
    return model_dir
