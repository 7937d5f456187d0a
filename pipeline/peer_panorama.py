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
from typing import Any

import pycolmap

from .fileio import InputError, write_json
from .stage import is_done, mark_done, stage_key

log = logging.getLogger(__name__)

NAME = "sfm"
confs: dict[str, dict[str, Any]] = {
    # render: PERSPECTIVE_OVERLAPPING (12 views) or PERSPECTIVE_NON_OVERLAPPING (4).
    "overlapping-sequential-incremental": {
        "render": "perspective_overlapping",
        "matcher": "sequential",
        "mapper": "incremental",
    },
}


def main(conf: dict[str, Any], frames: Path, camera_json: Path, out_dir: Path) -> Path:
    from pycolmap import panorama

    out_dir = Path(out_dir)
    model_dir = out_dir / "sfm" / "model"
    key = stage_key(NAME, conf, {"frames": frames, "camera": camera_json})
    if is_done(out_dir, NAME, key):
        return model_dir
    names = sorted(p.name for p in Path(frames).glob("*.png"))
    if len(names) < 3:
        raise InputError(f"{frames}: {len(names)} panorama(s); SfM needs at least 3")
    work = out_dir / "sfm"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    options = panorama.PanoramaReconstructionOptions(
        matcher=panorama.Matcher(conf["matcher"]),
        mapper=panorama.Mapper(conf["mapper"]),
        render_type=panorama.PanoRenderType(conf["render"]),
        random_seed=0,
        use_gpu=pycolmap.has_cuda,
        show_progress=False,
    )
    t0 = time.perf_counter()
    models = panorama.reconstruct(Path(frames), work, options)
    elapsed = time.perf_counter() - t0
    sizes = sorted((r.num_reg_frames() for r in models.values()), reverse=True)
    record: dict[str, Any] = {
        "frames": len(names),
        "models": sizes,
        "timings_s": {"total": elapsed},
        "mapper": conf["mapper"],
        "peer": "pycolmap.panorama " + pycolmap.__version__,
    }
    if not models:
        record.update(registered=[], registered_fraction=0.0)
        write_json(out_dir / "sfm.json", record)
        mark_done(out_dir, NAME, key, {"registered": 0})
        return model_dir
    best = max(models, key=lambda i: models[i].num_reg_frames())
    shutil.copytree(work / "sparse_equirectangular" / str(best), model_dir)
    model = pycolmap.Reconstruction(str(model_dir))
    registered = sorted(model.images[i].name for i in model.reg_image_ids())
    record.update(
        registered=registered,
        registered_fraction=len(registered) / len(names),
        points=model.num_points3D(),
    )
    write_json(out_dir / "sfm.json", record)
    log.info("sfm (pycolmap.panorama): %d of %d panoramas registered", len(registered), len(names))
    mark_done(out_dir, NAME, key, {"registered": len(registered)})
    return model_dir
