"""Equirectangular → nine views (000, Table 1): the rig's rotations, and a round trip."""

from __future__ import annotations

import math

import numpy as np
import pycolmap
import pytest

from pipeline.equirect import equirect_pixels, equirect_to_views, pinhole, remap_tables, view_maps
from pipeline.reproject import confs, nine_views, resolve_scheme

SHAFT = resolve_scheme(confs["paper"], "transverse", "rope")  # 000's shaft camera
PANO = pycolmap.Camera(model="EQUIRECTANGULAR", width=1024, height=512, params=[1024, 512])


def test_nine_views_are_rotations_in_the_papers_directions():
    views = nine_views(SHAFT)
    assert len(views) == 9 and "up" not in views  # the platform's face is dropped
    for rot, _ in views.values():
        assert np.allclose(rot @ rot.T, np.eye(3)) and np.isclose(np.linalg.det(rot), 1.0)
    forward = {name: rot[2] for name, (rot, _) in views.items()}
    assert np.allclose(forward["front"], [0, 0, 1]) and np.allclose(forward["down"], [0, 1, 0])
    assert np.allclose(forward["right"], [1, 0, 0])
    # the turned views sit halfway between the cube's horizontal faces
    assert np.degrees(np.arccos(forward["front-right"] @ forward["front"])) == pytest.approx(45)
    assert views["down"][1] == 120.0 and views["front"][1] == 90.0


def equirect_dirs(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit directions of panorama pixels (COLMAP's EQUIRECTANGULAR, all of the sphere)."""
    lon, lat = (u / PANO.width - 0.5) * 2 * math.pi, (v / PANO.height - 0.5) * math.pi
    return np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], -1)


def smooth_sphere_function(d: np.ndarray) -> np.ndarray:
    """A smooth function of the direction, to paint the panorama with."""
    return 0.5 + 0.25 * np.sin(3 * d[..., 0]) * np.cos(2 * d[..., 1]) + 0.2 * d[..., 2]


def test_views_show_the_sphere_where_their_rays_point():
    v, u = np.mgrid[0:512, 0:1024] + 0.5
    pano = (smooth_sphere_function(equirect_dirs(u, v)) * 255).astype(np.float32)
    views = nine_views(SHAFT)
    cams = {n: pinhole(128, fov) for n, (_, fov) in views.items()}
    maps = {n: view_maps(PANO, cams[n], rot) for n, (rot, _) in views.items()}
    images = equirect_to_views(pano, remap_tables(maps))
    for name, (rot, _) in views.items():
        cam = cams[name]
        vv, uu = np.mgrid[0:128, 0:128] + 0.5
        rays = np.c_[cam.cam_from_img(np.stack([uu.ravel(), vv.ravel()], 1)), np.ones(uu.size)]
        d = rays @ rot
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        want = smooth_sphere_function(d).reshape(128, 128) * 255
        inner = (slice(4, -4), slice(4, -4))  # away from the view borders
        # a smooth panorama sampled bilinearly: within a grey level or two
        assert np.abs(images[name][inner] - want[inner]).max() < 2.5, name


def test_maps_round_trip_to_the_view_pixels():
    rot, fov = nine_views(SHAFT)["front-left"]
    cam = pinhole(256, fov)
    mx, my = view_maps(PANO, cam, rot)
    # panorama pixel → direction → view pixel must return where the map came from
    d = equirect_dirs(mx.ravel() + 0.5, my.ravel() + 0.5)
    back = cam.img_from_cam(d @ rot.T)
    v, u = np.mgrid[0:256, 0:256] + 0.5
    err = np.hypot(back[:, 0] - u.ravel(), back[:, 1] - v.ravel())
    assert err.max() < 0.5
    assert math.isclose(float(np.median(err)), 0.0, abs_tol=1e-2)


def test_equirect_projection_is_pycolmaps_in_front_of_the_camera():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(1000, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.05  # pycolmap projects only z > 0
    assert np.abs(equirect_pixels(PANO, d) - PANO.img_from_cam(d)).max() < 1e-6


def test_stage_writes_nine_views_per_panorama_and_refuses_other_cameras(tmp_path):
    import json

    from formats.errors import InputError
    from formats.images import write_png
    from formats.names import frame_name
    from pipeline import reproject

    frames = tmp_path / "frames"
    for k in range(2):
        write_png(frames / frame_name(k), np.full((64, 128, 3), 40 * k, np.uint8))
    cam = tmp_path / "camera.json"
    cam.write_text(
        json.dumps({"model": "EQUIRECTANGULAR", "width": 128, "height": 64, "params": [128, 64]})
    )
    insp = tmp_path / "inspection.json"
    insp.write_text(
        json.dumps(
            {
                "section": "round",
                "diameter_m": 1.0,
                "frame_rate_hz": 5,
                "mount": "transverse",
                "probe": {"platform": "rope"},
            }
        )
    )
    conf = confs["paper"].model_copy(update={"size": 32})
    inputs = {"frames": frames, "camera": cam, "inspection": insp}
    out = reproject.main(conf, inputs, tmp_path / "run")
    info = json.loads(out.read_text())
    assert len(info["views"]) == 9 and info["frames"] == ["000000.png", "000001.png"]
    for name in info["views"]:
        assert sorted(p.name for p in (tmp_path / "run" / "views" / name).iterdir()) == [
            "000000.png",
            "000001.png",
        ]
    fisheye = tmp_path / "fisheye.json"
    fisheye.write_text(
        json.dumps(
            {
                "model": "OPENCV_FISHEYE",
                "width": 64,
                "height": 64,
                "params": [30, 30, 32, 32, 0, 0, 0, 0],
            }
        )
    )
    with pytest.raises(InputError, match="2:1 EQUIRECTANGULAR"):
        reproject.main(conf, {**inputs, "camera": fisheye}, tmp_path / "run2")


def test_the_pitched_layout_is_pycolmap_panoramas_twelve_views():
    scheme = resolve_scheme(confs["pitched-12"], "transverse", "rope")
    assert scheme["drop"] is None and scheme["widen"] is None
    views = nine_views(scheme)
    assert len(views) == 12
    pitches, yaws = [], []
    for rot, fov in views.values():
        assert np.allclose(rot @ rot.T, np.eye(3)) and np.isclose(np.linalg.det(rot), 1.0)
        assert fov == 90.0
        x, y, z = rot[2]  # the view's axis in the panorama camera (y down)
        pitches.append(round(math.degrees(math.asin(-y))))
        yaws.append(round(math.degrees(math.atan2(x, z))) % 360)
        assert rot[0] @ [0, 1, 0] == pytest.approx(0, abs=1e-12)  # no roll: x stays level
    assert sorted(pitches) == [-35] * 4 + [0] * 4 + [35] * 4
    assert sorted(y for y, p in zip(yaws, pitches, strict=True) if p == 35) == [45, 135, 225, 315]
    assert sorted(y for y, p in zip(yaws, pitches, strict=True) if p == 0) == [0, 90, 180, 270]


def test_the_methods_layout_follows_the_cameras_lenses():
    conf = confs["by-camera"]
    one = resolve_scheme(conf, "transverse", "rope", lenses=1)
    two = resolve_scheme(conf, "transverse", "rope", lenses=2)
    assert one["layout"] == "pitched" and len(nine_views(one)) == 12
    assert two["layout"] == "cube" and (two["drop"], two["widen"]) == ("up", "down")
    assert len(nine_views(two)) == 9
    # an explicit layout is kept whatever the camera
    assert resolve_scheme(confs["paper"], "axial", "crawler", lenses=1)["layout"] == "cube"
