"""The rig of the nine views as pycolmap gets it: reference sensor, relative rotations."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.equirect import pinhole
from pipeline.reproject import confs, nine_views, resolve_scheme
from pipeline.rig_sfm import rig_config, split_view_name


def views_json_like():
    scheme = nine_views(resolve_scheme(confs["paper"], "transverse", "rope"))
    out = {}
    for name, (rot, fov) in scheme.items():
        cam = pinhole(64, fov)
        out[name] = {
            "camera": {"model": "PINHOLE", "width": 64, "height": 64, "params": list(cam.params)},
            "cam_from_rig_rotation": rot.tolist(),
        }
    return out


def test_rig_config_turns_each_view_from_the_reference_by_its_rotation():
    views = views_json_like()
    config = rig_config(views)
    cams = config.cameras
    assert len(cams) == 9 and cams[0].ref_sensor and not any(c.ref_sensor for c in cams[1:])
    ref = np.array(views["front"]["cam_from_rig_rotation"])
    for cam, (name, v) in zip(cams, views.items(), strict=True):
        assert cam.image_prefix == f"{name}/"
        assert cam.camera.width == 64 and np.allclose(cam.camera.params, v["camera"]["params"])
        if cam.ref_sensor:
            continue
        rel = cam.cam_from_rig.rotation.matrix()
        # cam_from_ref · ref_from_pano = cam_from_pano, with no translation (one centre)
        assert np.allclose(rel @ ref, np.array(v["cam_from_rig_rotation"]), atol=1e-9)
        assert np.allclose(cam.cam_from_rig.translation, 0)
    down = next(c for c in cams if c.image_prefix == "down/")
    assert down.camera.params[0] < cams[0].camera.params[0]  # widened to 120°


def test_view_names_split_into_view_and_frame():
    assert split_view_name("front-left/000010.png") == ("front-left", "000010.png")


def test_overlapping_views_of_one_panorama():
    from pipeline.rig_sfm import overlapping_view_pairs

    pairs = set(overlapping_view_pairs(views_json_like(), 10.0))
    assert ("front", "front-right") in pairs and ("front", "down") in pairs  # 45° apart; 120° view
    assert ("front", "right") not in pairs  # two 90° cube faces only share an edge
    assert len(pairs) == 16  # 8 between neighbouring horizontals, 8 with the widened view


def test_each_direction_has_features_in_one_view_only():
    import pycolmap

    from pipeline.rig_sfm import nearest_view_masks

    views = views_json_like()
    masks = nearest_view_masks(views)
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(20000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    claimed, seen = np.zeros(len(dirs), int), np.zeros(len(dirs), bool)
    for name, v in views.items():
        cam = pycolmap.Camera(**v["camera"])
        rays = dirs @ np.array(v["cam_from_rig_rotation"]).T  # into the view
        ahead = rays[:, 2] > 1e-6
        uv = np.full((len(dirs), 2), -1.0)
        uv[ahead] = cam.img_from_cam(rays[ahead])
        inside = ahead & (uv >= 0).all(1) & (uv[:, 0] < cam.width) & (uv[:, 1] < cam.height)
        px = uv[inside].astype(int)
        hit = np.zeros(len(dirs), bool)
        hit[np.flatnonzero(inside)] = masks[name][px[:, 1], px[:, 0]]
        claimed += hit
        seen |= inside
    # Never twice from one centre, but at the pixels the borders between views cross.
    assert claimed.max() <= 2 and (claimed == 2).mean() < 0.03
    # Nearly every direction some view sees keeps its features in one of them.
    assert (claimed[seen] >= 1).mean() > 0.98


def test_the_registration_thresholds_reach_colmaps_incremental_mapper(monkeypatch, tmp_path):
    # Plumbing only: the mapper itself is run by the panoramic smoke tests.
    from pipeline import rig_sfm

    seen = {}

    def mapping(db, images, models, options):
        seen["inliers"] = options.mapper.abs_pose_min_num_inliers
        seen["ratio"] = options.mapper.abs_pose_min_inlier_ratio
        return {}

    monkeypatch.setattr(rig_sfm.pycolmap, "incremental_mapping", mapping)
    conf = rig_sfm.Conf(abs_pose_min_inliers=12, abs_pose_min_inlier_ratio=0.2)
    assert rig_sfm._map(conf, tmp_path / "db", tmp_path, tmp_path) == {}
    assert seen == {"inliers": 12, "ratio": pytest.approx(0.2)}
