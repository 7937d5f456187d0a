"""The renderer's optional denoiser (OIDN on the radiance, before the camera's noise)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.denoise import DenoiserMissingError, check_denoiser, denoise_radiance

SCENES = Path(__file__).resolve().parents[2] / "scenes"
BOREBENCH = Path(sys.executable).with_name("borebench")


def _radiance(variant, spp: int, denoise: str, seed: int) -> np.ndarray:
    from sim.mitsuba_scene import MitsubaScene
    from sim.motion import frame_times
    from sim.scene import build_scene_model
    from sim.spec import load_spec

    changes = {"render.denoise": denoise}
    spec = load_spec("tiny", resolution=(128, 128), spp=spp, frames=3, changes=changes)
    model = build_scene_model(spec)
    pose = model.trajectory.world_from_cam(frame_times(spec)[1:2])[0]
    scene = MitsubaScene(model)
    scene.set_frame(pose, pose, pose, float(model.trajectory.s(frame_times(spec)[1])))
    return scene.render(seed)


def test_a_denoised_frame_is_nearer_many_samples_than_the_raw_one(variant):
    reference = _radiance(variant, 64, "none", seed=7)
    raw = _radiance(variant, 4, "none", seed=1)
    denoised = _radiance(variant, 4, "oidn", seed=1)
    lit = reference.sum(axis=2) > 0

    def rmse(img):
        return float(np.sqrt(np.mean((img - reference)[lit] ** 2)))

    assert denoised.shape == raw.shape and np.isfinite(denoised).all()
    # Same light: the denoiser takes noise out, it does not brighten or darken the wall.
    assert denoised[lit].mean() == pytest.approx(reference[lit].mean(), rel=0.05)
    assert rmse(denoised) < 0.8 * rmse(raw)


def test_the_denoiser_repeats_itself_at_any_thread_count(monkeypatch):
    rng = np.random.default_rng(0)
    colour = rng.gamma(2.0, 1.0, (48, 64, 3)).astype(np.float32)
    albedo = rng.random((48, 64, 3)).astype(np.float32)
    normal = np.dstack([np.zeros((48, 64, 2)), np.ones((48, 64))]).astype(np.float32)
    monkeypatch.setenv("BOREBENCH_THREADS", "1")
    one = denoise_radiance(colour, albedo, normal)
    monkeypatch.setenv("BOREBENCH_THREADS", "2")
    assert np.array_equal(denoise_radiance(colour, albedo, normal), one)
    assert np.array_equal(denoise_radiance(colour, albedo, normal), one)


def test_a_denoiser_that_does_not_load_is_one_line_naming_the_option(tmp_path):
    check_denoiser("none")  # nothing to load
    # A pyoidn that fails to import stands in for one that is not installed.
    (tmp_path / "pyoidn.py").write_text("raise ImportError('no module named pyoidn')\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    code = "from sim.denoise import check_denoiser; check_denoiser('oidn')"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, env=env)
    assert DenoiserMissingError.__name__ in result.stderr.decode()
    result = subprocess.run(
        [str(BOREBENCH), "render", str(SCENES / "tiny.toml"), "-o", str(tmp_path / "out")]
        + ["--set", "render.denoise=oidn"],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert result.returncode == 1
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "render.denoise" in lines[0] and "pyoidn" in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_the_guide_pass_sees_what_the_wrapped_path_tracer_saw(variant):
    """The guides are rendered in a pass of their own (twice as fast as the aov integrator
    wrapping the path tracer); with the same seed and spp its rays are the same, so the
    radiance and the guides are bitwise those of the wrapped integrator."""
    import mitsuba as mi

    from sim.mitsuba_scene import GUIDES, MitsubaScene
    from sim.motion import frame_times
    from sim.scene import build_scene_model
    from sim.spec import load_spec

    changes = {"render.denoise": "oidn"}
    spec = load_spec("tiny", resolution=(96, 96), spp=4, frames=3, changes=changes)
    model = build_scene_model(spec)
    t = frame_times(spec)[1]
    pose = model.trajectory.world_from_cam(np.array([t]))[0]
    scene = MitsubaScene(model)
    scene.set_frame(pose, pose, pose, float(model.trajectory.s(t)))
    wrapped = mi.load_dict({"type": "aov", "aovs": GUIDES, "integrator": scene.scene.integrator()})
    both = np.array(mi.render(scene.scene, scene.params, integrator=wrapped, seed=5, spp=4))
    radiance = np.array(mi.render(scene.scene, scene.params, seed=5, spp=4))
    guides = np.array(mi.render(scene.scene, scene.params, integrator=scene._guides, seed=5, spp=4))
    assert guides.shape[-1] == 6 and np.abs(guides[..., 3:]).max() > 0.5  # unit normals
    assert np.array_equal(both[..., :3], radiance)
    assert np.array_equal(both[..., 3:], guides)
