"""Rendering `tiny` into a dataset: files as DESIGN.md lays out, consistent, reproducible."""

from __future__ import annotations

import json
import math

import numpy as np
import pycolmap
import pytest

from formats.video import count_frames, read_frames
from sim.render import DatasetExistsError, FrameRenderer, render_dataset
from sim.scene import build_scene_model
from sim.spec import parse_spec

FRAMES = 6


@pytest.fixture(scope="module")
def tiny_spec():
    import tomllib
    from pathlib import Path

    scenes = Path(__file__).resolve().parents[2] / "scenes"
    data = tomllib.loads((scenes / "tiny.toml").read_text())
    data["render"].update(frames=FRAMES, spp=4, depth=True)
    data["probe"]["camera"].update(width=128, height=128)
    return parse_spec(data), data


@pytest.fixture(scope="module")
def dataset(tiny_spec, tmp_path_factory, variant):
    spec, source = tiny_spec
    out = tmp_path_factory.mktemp("ds") / "tiny"
    render_dataset(spec, out, source=source)
    return out


def test_layout_is_as_designed(dataset):
    for rel in [
        "metadata.json",
        "observed/video.mp4",
        "observed/camera.json",
        "observed/inspection.json",
        "truth/trajectory.tum",
        "truth/camera.json",
        "truth/model/cameras.bin",
        "truth/model/images.bin",
        "truth/model/frames.bin",
        "truth/model/rigs.bin",
        "truth/surface.ply",
        "truth/atlas.png",
        "truth/atlas.json",
        "truth/centreline.json",
        "truth/defects.json",
        "truth/depth/000000.npy",
    ]:
        assert (dataset / rel).is_file(), rel
    assert not (dataset.parent / "tiny.partial").exists()
    assert not (dataset / "frames").exists()
    # observed/ holds nothing a real probe would not give.
    assert sorted(p.name for p in (dataset / "observed").iterdir()) == [
        "camera.json",
        "inspection.json",
        "video.mp4",
    ]


def test_frames_poses_and_model_agree(dataset):
    n = count_frames(dataset / "observed" / "video.mp4")
    tum = np.loadtxt(dataset / "truth" / "trajectory.tum")
    rec = pycolmap.Reconstruction(str(dataset / "truth" / "model"))
    assert n == FRAMES == len(tum) == rec.num_reg_images()
    meta = json.loads((dataset / "metadata.json").read_text())
    assert meta["frames"] == n and meta["variant"] in ("llvm_ad_rgb", "cuda_ad_rgb")
    assert {"borebench", "mitsuba", "drjit"} <= set(meta["versions"])
    # The TUM poses are world_from_cam; the model holds cam_from_world of the same poses.
    image = rec.find_image_with_name("000003.png")
    assert np.allclose(image.projection_center(), tum[3, 1:4], atol=1e-7)
    cam = rec.cameras[image.camera_id]
    assert cam.model.name == "OPENCV_FISHEYE" and cam.width == 128


def test_truth_depth_matches_the_surface(dataset):
    """Depth of the image centre: the ray along the optical axis meets the wall ahead."""
    import open3d as o3d

    depth = np.load(dataset / "truth" / "depth" / "000002.npy")
    assert depth.shape == (128, 128) and np.isinf(depth[0, 0])  # outside the image circle
    mesh = o3d.io.read_triangle_mesh(str(dataset / "truth" / "surface.ply"))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    rec = pycolmap.Reconstruction(str(dataset / "truth" / "model"))
    image = rec.find_image_with_name("000002.png")
    cam = rec.cameras[image.camera_id]
    world_from_cam = image.cam_from_world().inverse()
    rng = np.random.default_rng(0)
    for v, u in rng.integers(40, 88, size=(10, 2)):
        ray_cam = cam.cam_ray_from_img(np.array([u + 0.5, v + 0.5]))
        d = world_from_cam.rotation.matrix() @ ray_cam
        o = world_from_cam.translation
        hit = scene.cast_rays(o3d.core.Tensor([[*o, *d]], dtype=o3d.core.float32))
        assert depth[v, u] == pytest.approx(hit["t_hit"].numpy()[0], rel=1e-4, abs=1e-6)


def test_atlas_mapping_and_defects(dataset):
    atlas = json.loads((dataset / "truth" / "atlas.json").read_text())
    assert atlas["coords"] == "s-theta" and atlas["s_start_m"] == 0.0
    assert atlas["height_px"] == round(0.1 * atlas["px_per_m"])
    assert atlas["perimeter_m"] == pytest.approx(math.pi * 0.02, rel=1e-6)
    defects = json.loads((dataset / "truth" / "defects.json").read_text())["defects"]
    hole = next(d for d in defects if d["type"] == "hole")
    assert hole["s"] == pytest.approx(0.055) and hole["theta"] == pytest.approx(math.pi / 2)
    assert hole["perimeter_fraction"] == pytest.approx(0.25)


def test_existing_output_is_refused(dataset, tiny_spec):
    with pytest.raises(DatasetExistsError, match="--overwrite"):
        render_dataset(tiny_spec[0], dataset)


def test_same_spec_and_seed_give_identical_frames(tiny_spec, variant):
    spec, _ = tiny_spec
    spec = spec.model_copy(update={"render": spec.render.model_copy(update={"frames": 2})})
    images = []
    for _ in range(2):
        model = build_scene_model(spec)
        renderer = FrameRenderer(model, np.array([0.0125, 0.1125]))
        images.append([renderer.render(k)[0] for k in range(2)])
    assert all(np.array_equal(a, b) for a, b in zip(*images, strict=True))
    other = spec.model_copy(update={"seed": spec.seed + 1})
    renderer = FrameRenderer(build_scene_model(other), np.array([0.0125]))
    assert not np.array_equal(renderer.render(0)[0], images[0][0])


def test_video_decodes_to_the_rendered_frames(dataset):
    frames = [f for _, _, f in read_frames(dataset / "observed" / "video.mp4")]
    assert len(frames) == FRAMES and frames[0].shape == (128, 128, 3)
    assert frames[0].mean() > 5  # lit by the LEDs, not black


def test_interrupted_render_resumes(tiny_spec, tmp_path, variant, monkeypatch):
    """A render stopped after 2 frames picks them up again and finishes."""
    spec, source = tiny_spec
    spec = spec.model_copy(update={"render": spec.render.model_copy(update={"depth": False})})
    out = tmp_path / "resumed"
    calls = []
    original = FrameRenderer.render

    def failing(self, k):
        calls.append(k)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return original(self, k)

    monkeypatch.setattr(FrameRenderer, "render", failing)
    with pytest.raises(KeyboardInterrupt):
        render_dataset(spec, out, source=source)
    assert (
        not out.exists() and len(list((tmp_path / "resumed.partial" / "frames").glob("*.png"))) == 2
    )
    monkeypatch.setattr(FrameRenderer, "render", original)
    rendered = []
    render_dataset(spec, out, source=source, progress=lambda done, total: rendered.append(done))
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["timings"]["frames_rendered_now"] == FRAMES - 2
    assert count_frames(out / "observed" / "video.mp4") == FRAMES
