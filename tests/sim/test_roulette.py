"""Russian roulette in the lit pass: unbiased, and kept out of the laser's pass."""

from __future__ import annotations

import numpy as np
import pytest


def _model(rr_depth: int, laser: bool = False, max_depth: int = 3):
    from sim.scene import build_scene_model
    from sim.spec import load_spec

    preset = "stainless-80mm" if laser else "tiny"
    changes = {"render.rr_depth": rr_depth, "render.denoise": "none", "render.max_depth": max_depth}
    spec = load_spec(preset, resolution=(96, 96), spp=64, frames=3, changes=changes)
    return build_scene_model(spec)


def _radiance(model, seed: int) -> np.ndarray:
    from sim.mitsuba_scene import MitsubaScene
    from sim.motion import frame_times

    t = frame_times(model.spec)[1]
    pose = model.trajectory.world_from_cam(np.array([t]))[0]
    scene = MitsubaScene(model)
    scene.set_frame(pose, pose, pose, float(model.trajectory.s(t)))
    return scene.render(seed)


def test_roulette_from_the_first_bounce_keeps_the_light(variant):
    whole = _radiance(_model(64), seed=3)
    roulette = _radiance(_model(1), seed=3)
    lit = whole.sum(axis=2) > 0
    assert not np.array_equal(whole, roulette)  # paths were ended
    # Unbiased: the kept paths carry the ended ones' share. tiny's interreflection is
    # 13 % of its light (measured: 58.60 whole, 58.62 with roulette, 50.84 direct only),
    # so paths ended without their weight going to the kept ones would show.
    assert roulette[lit].mean() == pytest.approx(whole[lit].mean(), rel=0.01)
    direct = _radiance(_model(64, max_depth=2), seed=3)[lit].mean()
    assert abs(roulette[lit].mean() - whole[lit].mean()) < 0.3 * (whole[lit].mean() - direct)


def test_the_laser_pass_never_plays_roulette():
    from sim.mitsuba_scene import scene_dict
    from sim.spec import NO_ROULETTE

    model = _model(1, laser=True)
    assert scene_dict(model)["integrator"]["rr_depth"] == 1
    assert scene_dict(model, laser_pass=True)["integrator"]["rr_depth"] == NO_ROULETTE


def test_roulette_is_on_by_default_only_where_a_denoiser_takes_its_noise_out():
    from sim.spec import NO_ROULETTE, load_spec

    def depth(denoise: str) -> int:
        return load_spec("tiny", changes={"render.denoise": denoise}).render.roulette_depth

    assert depth("oidn") == 1 and depth("none") == NO_ROULETTE
    assert load_spec("tiny", changes={"render.rr_depth": 2}).render.roulette_depth == 2
