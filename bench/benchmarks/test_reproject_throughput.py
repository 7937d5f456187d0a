"""Reprojection throughput (000's first stage): a 3840×1920 equirectangular panorama into
the nine 1024×1024 views, remap tables precomputed (issue 4's goal: ≥ 20 panoramas/s)."""

from __future__ import annotations

import numpy as np
import pycolmap

from pipeline.equirect import equirect_to_views, pinhole, remap_tables, view_maps
from pipeline.reproject import confs, nine_views, resolve_scheme


def test_equirect_to_nine_views_throughput(benchmark, per_second):
    pano = pycolmap.Camera(model="EQUIRECTANGULAR", width=3840, height=1920, params=[3840, 1920])
    views = nine_views(resolve_scheme(confs["paper"], "transverse", "rope"))
    # 000 made 1024 px views of its 5.7K video.
    maps = {n: view_maps(pano, pinhole(1024, fov), rot) for n, (rot, fov) in views.items()}
    image = np.random.default_rng(0).integers(0, 255, (1920, 3840, 3), dtype=np.uint8)
    out = benchmark(equirect_to_views, image, remap_tables(maps))
    assert len(out) == 9 and all(v.shape == (1024, 1024, 3) for v in out.values())
    per_second("panoramas_per_s", 1.0)
