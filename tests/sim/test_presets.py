"""Every preset builds its scene and renders a frame that shows a lit pipe (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.spec import SCENES_DIR, load_spec

PRESETS = sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


@pytest.mark.slow
@pytest.mark.parametrize("name", PRESETS)
def test_preset_renders_a_lit_frame(variant, name):
    from sim.motion import check_clearance, frame_times
    from sim.render import FrameRenderer
    from sim.scene import build_scene_model

    spec = load_spec(name, spp=1, frames=2)
    cam = spec.probe.camera
    scale = 128 / cam.width
    spec = load_spec(name, spp=1, frames=2, resolution=(128, 2 * round(cam.height * scale / 2)))
    model = build_scene_model(spec)
    times = frame_times(spec)
    check_clearance(spec, model.trajectory, times)
    image, factor = FrameRenderer(model, times).render(1)
    assert image.dtype == np.uint8 and image.shape[1] == 128
    # The pipe is lit and exposed: neither black nor blown out, with texture in it.
    assert 15 < image.mean() < 200, image.mean()
    assert image.std() > 5
    assert 1e-3 < factor < 1e3
