"""The classic OpenCV SfM of 003 (`pipeline/opencv_sfm.py`, stage `classic_sfm`) on
analytic inputs: two-view geometry, PnP, triangulation, bundle adjustment, the whole
incremental loop on synthetic features; and the Middlebury reader's bad inputs."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from bench.metrics.trajectory import umeyama
from formats.errors import InputError
from formats.middlebury import parse_par, read_middlebury
from pipeline import classic_sfm
from pipeline import opencv_sfm as cv_sfm

K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])


def look_at(centre, target=(0.0, 0.0, 0.0), up=(0.0, -1.0, 0.0)):
    """cam_from_world (R, t) of a camera at `centre` looking at `target` (OpenCV axes)."""
    centre = np.asarray(centre, float)
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up, float), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ centre


def ring(n: int, radius: float = 4.0, step_deg: float = 12.0):
    """Cameras on an arc around the origin, looking at it."""
    out = []
    for k in range(n):
        a = math.radians(step_deg * k)
        out.append(look_at((radius * math.sin(a), 0.3 * math.cos(3 * a), -radius * math.cos(a))))
    return out


def scene(n_points: int = 400, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n_points, 3))


def rotation_error_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(np.clip(cos, -1, 1)))


def test_two_view_geometry_recovers_a_known_relative_pose():
    rng = np.random.default_rng(1)
    X = scene(300)
    (R1, t1), (R2, t2) = ring(2, step_deg=15)
    x1 = cv_sfm.project(K, R1, t1, X)[0] + rng.normal(0, 0.3, (len(X), 2))
    x2 = cv_sfm.project(K, R2, t2, X)[0] + rng.normal(0, 0.3, (len(X), 2))
    # a fifth of the matches are wrong
    wrong = rng.choice(len(X), 60, replace=False)
    x2[wrong] = rng.uniform([0, 0], [640, 480], (60, 2))
    F, inl = cv_sfm.fundamental_inliers(x1, x2, threshold_px=1.0)
    assert F is not None
    truth_in = np.ones(len(X), bool)
    truth_in[wrong] = False
    assert (inl & ~truth_in).sum() <= 3 and inl[truth_in].mean() > 0.85
    R, t, mask = cv_sfm.relative_pose(x1[inl], x2[inl], K, threshold_px=1.0)
    R_true = R2 @ R1.T
    t_true = t2 - R_true @ t1
    assert rotation_error_deg(R, R_true) < 0.5
    assert angle_deg(t, t_true) < 2.0  # the direction; recoverPose gives |t| = 1
    assert math.isclose(np.linalg.norm(t), 1.0, rel_tol=1e-6)
    assert mask.mean() > 0.8
    F_poses = cv_sfm.fundamental_from_poses(K, (R1, t1), (R2, t2))
    x1_true = cv_sfm.project(K, R1, t1, X)[0]
    x2_true = cv_sfm.project(K, R2, t2, X)[0]
    d = cv_sfm.epipolar_distances(F_poses, x1_true[:20], x2_true[:20])
    assert np.diagonal(d).max() < 1e-6


def test_triangulation_and_pnp_registration_on_a_synthetic_scene():
    rng = np.random.default_rng(2)
    X = scene(250)
    (R1, t1), (R2, t2), (R3, t3) = ring(3, step_deg=10)
    x1 = cv_sfm.project(K, R1, t1, X)[0] + rng.normal(0, 0.2, (len(X), 2))
    x2 = cv_sfm.project(K, R2, t2, X)[0] + rng.normal(0, 0.2, (len(X), 2))
    Xt, ok = cv_sfm.triangulate(K, (R1, t1), (R2, t2), x1, x2, max_reproj_px=2.0)
    assert ok.mean() > 0.95
    assert np.median(np.linalg.norm(Xt[ok] - X[ok], axis=1)) < 0.01  # scene of 2 m
    # a point behind both cameras is refused
    behind = cv_sfm.project(K, R1, t1, X[:1])[0]
    Xb, okb = cv_sfm.triangulate(K, (R1, t1), (R1, t1 + [0.5, 0, 0]), behind, behind)
    assert not okb.any()
    # the third view from the triangulated points, with a quarter of them mismatched
    x3 = cv_sfm.project(K, R3, t3, X)[0] + rng.normal(0, 0.2, (len(X), 2))
    wrong = rng.choice(len(X), len(X) // 4, replace=False)
    x3[wrong] += rng.uniform(20, 80, (len(wrong), 2))
    R, t, inl = cv_sfm.register_pnp(Xt[ok], x3[ok], K, threshold_px=2.0, min_inliers=15)
    assert rotation_error_deg(R, R3) < 0.2
    assert np.linalg.norm(cv_sfm.centre(R, t) - cv_sfm.centre(R3, t3)) < 0.02  # 4 m away
    assert not inl[np.isin(np.flatnonzero(ok), wrong)].any()
    # too few points: no pose
    assert cv_sfm.register_pnp(Xt[:5], x3[:5], K, min_inliers=15) is None


def test_bundle_adjustment_reduces_a_known_perturbation():
    rng = np.random.default_rng(3)
    X = scene(200)
    poses = ring(5, step_deg=12)
    cam = np.repeat(np.arange(5), len(X))
    pt = np.tile(np.arange(len(X)), 5)
    xy = np.concatenate([cv_sfm.project(K, R, t, X)[0] for R, t in poses])
    xy += rng.normal(0, 0.2, xy.shape)
    obs = cv_sfm.Observations(cam, pt, xy)
    rv = np.array([cv2.Rodrigues(R)[0].ravel() for R, _ in poses])
    tv = np.array([t for _, t in poses])
    rv_p, tv_p = rv.copy(), tv.copy()
    rv_p[1:] += rng.normal(0, 0.01, (4, 3))  # about half a degree
    tv_p[1:] += rng.normal(0, 0.05, (4, 3))  # 5 cm at 4 m
    X_p = X + rng.normal(0, 0.02, X.shape)
    res = cv_sfm.bundle_adjust(K, rv_p, tv_p, X_p, obs, fixed_cams=(0,), max_evaluations=50)
    assert res.rms_before_px > 10
    assert res.rms_after_px < 0.3  # the noise is 0.2 px per coordinate
    true_c = np.array([cv_sfm.centre(R, t) for R, t in poses])

    def centres(rvecs, tvecs):
        return np.array(
            [cv_sfm.centre(cv2.Rodrigues(r)[0], t) for r, t in zip(rvecs, tvecs, strict=True)]
        )

    def err(c):
        sim = umeyama(c, true_c)
        return np.sqrt(np.mean(np.sum((sim.apply(c) - true_c) ** 2, 1)))

    before, after = err(centres(rv_p, tv_p)), err(centres(res.rvecs, res.tvecs))
    assert after < before / 5 and after < 0.01
    assert np.allclose(res.rvecs[0], rv[0]) and np.allclose(res.tvecs[0], tv[0])  # the gauge
    c = centres(res.rvecs, res.tvecs)
    c_p = centres(rv_p, tv_p)  # and the scale: camera 1 stays as far from camera 0
    assert math.isclose(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c_p[1] - c_p[0]), rel_tol=1e-3)


def synthetic_features(poses, X, rng, noise_px=0.2, visible=0.8):
    """What SIFT would give on views of a scene whose every point has its own
    descriptor: each view sees most points, with noise on the pixels and descriptors;
    with the point of each keypoint."""
    desc = rng.uniform(0, 100, (len(X), 128)).astype(np.float32)
    features, ids = [], []
    for R, t in poses:
        uv, z = cv_sfm.project(K, R, t, X)
        seen = (z > 0) & (rng.uniform(size=len(X)) < visible)
        order = rng.permutation(np.flatnonzero(seen))
        xy = uv[order] + rng.normal(0, noise_px, (len(order), 2))
        d = desc[order] + rng.normal(0, 2, (len(order), 128)).astype(np.float32)
        features.append(cv_sfm.Features(xy, d))
        ids.append(order)
    return features, ids


@pytest.mark.parametrize("bundle", [True, False])
def test_incremental_sfm_registers_every_view_of_a_synthetic_ring(bundle):
    rng = np.random.default_rng(4)
    X = scene(300)
    poses = ring(6, step_deg=10)
    features, _ = synthetic_features(poses, X, rng)
    pairs = [(i, j) for i in range(6) for j in range(i + 1, 6)]
    verified = cv_sfm.verify_pairs(features, pairs, ratio=0.65, guided_px=2.0)
    assert len(verified) == len(pairs)
    result = cv_sfm.incremental_sfm(features, verified, K, cv_sfm.SfmOptions(bundle=bundle))
    assert sorted(result.poses) == list(range(6))
    est = np.array([cv_sfm.centre(*result.poses[k]) for k in range(6)])
    true_c = np.array([cv_sfm.centre(R, t) for R, t in poses])
    sim = umeyama(est, true_c)
    rmse = np.sqrt(np.mean(np.sum((sim.apply(est) - true_c) ** 2, 1)))
    assert rmse < 0.01  # cameras 4 m from a 2 m scene, 0.8 m apart
    assert len(result.points) > 150
    assert all(len(track) >= 2 for track in result.point_tracks)
    assert bool(result.stats["bundle"]) is bundle


def test_guided_matching_keeps_the_ratio_and_the_epipolar_band():
    rng = np.random.default_rng(5)
    X = scene(200)
    (R1, t1), (R2, t2) = ring(2, step_deg=12)
    (f1, f2), (id1, id2) = synthetic_features([(R1, t1), (R2, t2)], X, rng, visible=1.0)
    m = cv_sfm.match_ratio(f1.desc, f2.desc, 0.65)
    F, inl = cv_sfm.fundamental_inliers(f1.xy[m[:, 0]], f2.xy[m[:, 1]])
    g = cv_sfm.guided_matches(f1, f2, F, 0.65, 2.0)
    d = cv_sfm.epipolar_distances(F, f1.xy[g[:, 0]], f2.xy[g[:, 1]])
    assert np.diagonal(d).max() <= 2.0
    assert len(np.unique(g[:, 1])) == len(g)  # one to one
    assert len(g) >= inl.sum()
    assert (id1[g[:, 0]] == id2[g[:, 1]]).mean() > 0.99  # a match joins the same point
    # no keypoint near any epipolar line: no match, an empty (0, 2) array
    far = cv_sfm.Features(f2.xy + [0.0, 5000.0], f2.desc)
    assert cv_sfm.guided_matches(f1, far, F, 0.65, 2.0).shape == (0, 2)
    assert len(g) > 0.95 * len(X)


# ------------------------------------------------------------------ Middlebury reader

GOOD_LINE = "img{k:04d}.png 1520.4 0 302.32 0 1525.9 246.87 0 0 1 1 0 0 0 1 0 0 0 1 0.01 0.02 0.6"


def write_set(folder, lines, sizes=None):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "set_par.txt").write_text("\n".join(lines) + "\n")
    for k, (w, h) in enumerate(sizes or []):
        cv2.imwrite(str(folder / f"img{k:04d}.png"), np.zeros((h, w), np.uint8))
    return folder


def one_line(err) -> str:
    text = str(err.value)
    assert "\n" not in text
    return text


def test_middlebury_par_is_read_into_known_cameras(tmp_path):
    folder = write_set(
        tmp_path / "set", ["2", GOOD_LINE.format(k=0), GOOD_LINE.format(k=1)], [(64, 48)] * 2
    )
    views, size = read_middlebury(folder)
    assert size == (64, 48) and [v.name for v in views] == ["img0000.png", "img0001.png"]
    assert views[0].K[0, 2] == 302.32 and np.allclose(views[0].centre, [-0.01, -0.02, -0.6])


def test_a_folder_without_a_par_file_is_one_line(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError) as err:
        read_middlebury(tmp_path / "empty")
    assert "no *_par.txt" in one_line(err) and str(tmp_path / "empty") in one_line(err)


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("img0001.png 1520.4 0 302.32", "set_par.txt:3: expected an image name and 21 numbers"),
        (GOOD_LINE.format(k=1).replace("0.6", "zero"), "set_par.txt:3: 'zero' is not a number"),
        (
            GOOD_LINE.format(k=1).replace("1 0 0 0 1 0 0 0 1", "2 0 0 0 1 0 0 0 1"),
            "set_par.txt:3: R is not a rotation matrix",
        ),
        (GOOD_LINE.format(k=1).replace("1520.4", "-1"), "set_par.txt:3: K is not a camera"),
    ],
)
def test_a_malformed_par_line_names_the_file_and_the_line(tmp_path, line, expected):
    folder = write_set(tmp_path / "set", ["2", GOOD_LINE.format(k=0), line], [(64, 48)] * 2)
    with pytest.raises(InputError) as err:
        read_middlebury(folder)
    assert expected in one_line(err)


def test_a_wrong_image_count_or_a_missing_image_is_named(tmp_path):
    with pytest.raises(InputError, match=r"set_par.txt:1: says 3 images, the file lists 1"):
        parse_par("3\n" + GOOD_LINE.format(k=0), "set_par.txt")
    with pytest.raises(InputError, match=r"set_par.txt:1: expected the number of images"):
        parse_par("three\n", "set_par.txt")
    folder = write_set(tmp_path / "set", ["2", GOOD_LINE.format(k=0), GOOD_LINE.format(k=1)])
    cv2.imwrite(str(folder / "img0000.png"), np.zeros((48, 64), np.uint8))
    with pytest.raises(InputError) as err:
        read_middlebury(folder)
    assert "image img0001.png is missing or unreadable" in one_line(err)


def test_images_of_mixed_sizes_are_refused_with_their_names(tmp_path):
    lines = ["3", *(GOOD_LINE.format(k=k) for k in range(3))]
    folder = write_set(tmp_path / "set", lines, [(64, 48), (64, 48), (32, 48)])
    with pytest.raises(InputError) as err:
        read_middlebury(folder)
    text = one_line(err)
    assert "images of different sizes" in text
    assert "32x48: img0002.png" in text and "64x48: img0000.png, img0001.png" in text


def test_the_classic_stage_refuses_a_frame_of_another_size_naming_it(tmp_path):
    from formats.observed import write_camera

    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "000000.png"), np.zeros((48, 64, 3), np.uint8))
    cv2.imwrite(str(frames / "000001.png"), np.zeros((40, 64, 3), np.uint8))
    write_camera(
        tmp_path / "camera.json",
        {"model": "PINHOLE", "width": 64, "height": 48, "params": [50, 50, 32, 24]},
    )
    inputs = {"frames": frames, "camera": tmp_path / "camera.json", "mask": None}
    with pytest.raises(InputError) as err:
        classic_sfm.main(classic_sfm.confs["bundle-adjusted"], inputs, tmp_path / "run")
    assert "000001.png: 64x40 pixels, the camera is 64x48" in one_line(err)


@pytest.mark.slow
def test_classic_reconstructs_tiny_end_to_end(tiny_dataset, tmp_path):
    """The fisheye frames through the pinhole view, the model as pycolmap's stage writes
    it, and every later stage of videoscope-unwrap's chain reading it unchanged."""
    import json

    from pipeline.runner import reconstruct

    result = reconstruct(tiny_dataset, "classic", tmp_path / "run")
    assert result.status == "complete", result.reason
    info = json.loads((tmp_path / "run" / "sfm.json").read_text())
    assert info["mapper"] == "classic-opencv" and info["registered_fraction"] >= 0.9
    assert info["pinhole_view"]["fisheye_fov_deg"] == 120.0
    for name in ("sparse/cameras.bin", "fit.json", "panorama.png", "mesh.ply"):
        assert (tmp_path / "run" / name).is_file(), name
